"""``shearseg solve``: solve the segregation model (exact or finite volume)."""

from __future__ import annotations

import argparse

NAME = "solve"
HELP = "solve the segregation model phi_t + (q phi (phi - 1))_z = D phi_zz (exact or FV)"
ORDER = 10
DESCRIPTION = """\
Solve the kinetic-sieving segregation model on 0 <= z <= 1 with no flux through the walls and
the small-over-large initial condition with the interface at --z0. The segregation rate is
q(z) = s |du/dz| for the exponential profile u = u0 exp(-z/lam) + c (the paper's fit, default),
the linear profile u = u0 (1 - z) + c, or a measured profile (--profile-file, columns z and u).

--method exact uses characteristics and shocks (exponential and linear profiles, no diffusion);
--method fv the second-order finite-volume solver (any profile, optional --diffusion D).
Time is in seconds when --s is in 1/s (default), dimensionless with --dimensionless.

--json prints one JSON object with t0, t1, tf (for fv: the time at which the computed profile
reaches the segregated state) and, for fv, mass_error.
"""
EXAMPLES = """\
examples:
  shearseg solve --json                                    # the paper: t_f ~ 704 s
  shearseg solve --s 16.2 --dimensionless --plot fig5.png  # Fig. 5 (t_f = 1)
  shearseg solve --method fv --cells 800 --times 10,100,700 --out solution.nc --json
  shearseg solve --method fv --diffusion 1e-4 --t-end 3000 --plot diffusion.png
"""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``shearseg solve``."""
    parser.add_argument("--profile", choices=["exponential", "linear"], default="exponential",
                        help="shear profile (default: %(default)s)")
    parser.add_argument("--profile-file", metavar="TABLE", default=None,
                        help="measured profile: CSV/Parquet with columns z and u (dimensionless);"
                             " implies --method fv")
    parser.add_argument("--u0", type=float, default=0.866,
                        help="profile amplitude u0, dimensionless (default: %(default)s)")
    parser.add_argument("--lam", type=float, default=0.205,
                        help="decay length lambda, dimensionless (default: %(default)s)")
    parser.add_argument("--c", type=float, default=0.134,
                        help="solid-body velocity c, dimensionless (default: %(default)s)")
    parser.add_argument("--s", type=float, default=0.023, metavar="PER_S",
                        help="segregation rate constant s, 1/s (default: %(default)s)")
    parser.add_argument("--dimensionless", action="store_true",
                        help="treat --s and all times as dimensionless instead of 1/s and s")
    parser.add_argument("--z0", type=float, default=0.5,
                        help="initial interface, dimensionless, in (0, 1) (default: %(default)s)")
    parser.add_argument("--method", choices=["exact", "fv"], default="exact",
                        help="exact solution or finite volumes (default: %(default)s)")
    parser.add_argument("--cells", type=int, default=800,
                        help="number of cells, >= 10 (default: %(default)s)")
    parser.add_argument("--diffusion", type=float, default=0.0, metavar="D",
                        help="diffusivity D, dimensionless length^2 per time unit (fv only)")
    parser.add_argument("--limiter", default="mc",
                        choices=["mc", "minmod", "vanleer", "superbee", "none"],
                        help="slope limiter of the fv solver (default: %(default)s)")
    parser.add_argument("--t-end", type=float, default=None, metavar="T",
                        help="last time (default: 1.2 t_f of the exact solution)")
    parser.add_argument("--nt", type=int, default=241,
                        help="number of output times from 0 to --t-end (default: %(default)s)")
    parser.add_argument("--times", default=None, metavar="T1,T2,...",
                        help="output times instead of --t-end/--nt (comma-separated)")
    parser.add_argument("--out", metavar="NC", default=None,
                        help="write phi(t, z) as NetCDF")
    parser.add_argument("--plot", metavar="PNG", default=None,
                        help="write the Fig. 5 contour plot")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def _parse_times(text: str) -> list[float]:
    from ..errors import InputError

    try:
        return [float(v) for v in text.split(",") if v.strip()]
    except ValueError as exc:
        raise InputError(f"--times {text!r}: expected comma-separated numbers") from exc


def run(args: argparse.Namespace) -> int:
    """Run the command (see ``shearseg solve --help``)."""
    import logging

    import numpy as np

    from .._io import read_table
    from ..cli import print_json
    from ..errors import InputError, check_finite
    from ..model import (
        ExactSolution,
        ExponentialProfile,
        LinearProfile,
        MeasuredProfile,
        ShearProfile,
        solve_fv,
    )

    log = logging.getLogger("shearseg")
    if args.cells < 10:
        raise InputError(f"--cells {args.cells}: expected an integer >= 10")
    if args.nt < 2:
        raise InputError(f"--nt {args.nt}: expected >= 2")
    t_unit = "1" if args.dimensionless else "s"
    profile: ShearProfile
    if args.profile_file:
        tab = read_table(args.profile_file, required=["z", "u"], what="profile table")
        profile = MeasuredProfile(tab["z"].to_numpy(float), tab["u"].to_numpy(float),
                                  name=str(args.profile_file))
        method = "fv"
    elif args.profile == "linear":
        profile = LinearProfile(u0=args.u0, c=args.c)
        method = args.method
    else:
        profile = ExponentialProfile(u0=args.u0, lam=args.lam, c=args.c)
        method = args.method
    if method == "exact" and args.diffusion:
        raise InputError("--diffusion: the exact solution has no diffusion; use --method fv")
    check_finite("--diffusion", args.diffusion)

    exact = None
    if not args.profile_file:
        try:
            exact = ExactSolution(profile, s=args.s, z0=args.z0, t_unit=t_unit)
        except InputError as exc:
            if method == "exact" or "lam" not in str(exc):
                raise
            log.info("no exact solution for comparison: %s", exc)  # fv works for any lam
    if args.times is not None:
        times = np.asarray(_parse_times(args.times))
    else:
        if args.t_end is None:
            if exact is None:
                raise InputError("--t-end: required here (no exact t_f to scale the default)")
            t_end = 1.2 * exact.tf
        else:
            t_end = float(check_finite("--t-end", args.t_end))
            if t_end <= 0:
                raise InputError(f"--t-end {t_end!r}: must be positive")
        times = np.linspace(0.0, t_end, args.nt)

    if method == "exact":
        assert exact is not None
        sol = exact.solve(times, cells=args.cells)
    else:
        sol = solve_fv(profile, s=args.s, z0=args.z0, times=times, cells=args.cells,
                       diffusion=args.diffusion, limiter=args.limiter, t_unit=t_unit)
    log.info("%s", sol.report())

    out: dict[str, object] = {"method": method, "t_unit": t_unit, **sol.events}
    if method == "fv":
        out["mass_error"] = sol.diagnostics["mass_error"]
        out["steps"] = sol.diagnostics["steps"]
        out["cpu_s"] = sol.diagnostics["cpu_s"]
        if exact is not None and not args.diffusion:
            out["tf_exact"] = exact.tf
    out["z_final"] = 1.0 - args.z0
    out["cells"] = args.cells
    out["params"] = sol.params
    if args.out:
        out["out"] = str(sol.save(args.out))
    if args.plot:
        from ..plots import save_figure

        ax = sol.plot()
        out["plot"] = str(save_figure(ax.figure, args.plot))
    if args.json:
        print_json(out)
    else:
        u = "" if t_unit == "1" else " s"
        print(f"t0 = {sol.events['t0']:.6g}{u}, t1 = {sol.events['t1']:.6g}{u}, "
              f"tf = {sol.events['tf']:.6g}{u}")
    return 0
