"""``shearseg fit-phi``: fit the segregation model (s, D, kappa) to a field phi(z, t)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

NAME = "fit-phi"
HELP = "fit the finite-volume model's phi(z,t) (s, D, kappa) to a measured field"
ORDER = 75
DESCRIPTION = """\
Weighted least-squares fit (lmfit, with standard errors) of the finite-volume segregation
model to a concentration field phi(z, t) (a table t_s, z_mm, phi [, phi_err], e.g. phi.parquet
of `shearseg dem` or phi_wall.parquet of `shearseg concentration`), inside the central region
--z-bottom-mm .. --z-top-mm rescaled to z in [0, 1]. The velocity profile u = u0 exp(-z/lam) + c
comes from `shearseg profile` / `shearseg dem` (--u0, --lam, --c); for a flow whose profile is not
exponential (a chute, a plane Couette cell) give the measured one instead, --profile-table
profile.csv (z_mm and u_mm_s, or the u_mean_mm_s / u_mode_mm_s columns of `shearseg dem`),
smoothed by a spline and scaled by its largest speed in the central region. The initial
condition is the field's first time; the model is compared with the field's bins at every
later time (NaN bins, i.e. empty ones, left out; bins outside the central region left out and
counted).

--flux symmetric is the paper's flux q phi (phi - 1); --flux asymmetric is Gajjar & Gray's
(2014) q phi (phi - 1) (1 - kappa phi), kappa = 0 giving back the paper's. --fit chooses what is
fitted (s, D, kappa); the others stay at --s/--D/--kappa. D is in units of the central-region
thickness squared per second (D_mm2_s in mm^2/s).

Prints s_per_s, D, kappa (each with _err), l1_misfit (mean |phi_model - phi| over the fitted
points), n_points and more; exit status 1 when the fit did not converge."""
EXAMPLES = """\
examples:
  shearseg fit-phi dem_out/phi.parquet --u0 0.92 --lam 0.25 --c 0.08 --z-bottom-mm 6 \\
      --z-top-mm 35 --fit s --json
  shearseg fit-phi phi.csv --u0 0.92 --lam 0.25 --c 0.08 --z-bottom-mm 6 --z-top-mm 35 \\
      --fit s,D --plot fit.png
  shearseg fit-phi phi.csv ... --flux asymmetric --fit s,kappa
  shearseg fit-phi chute/phi.parquet --profile-table chute/profile.csv --z-bottom-mm 9 \
      --z-top-mm 33 --fit s,D
"""

FLAG_NAMES = {"s_per_s": "--s", "field_table": "PHI", "profile": "--profile-table"}


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("field", type=Path, metavar="PHI",
                        help="field table t_s, z_mm, phi [, phi_err] (.parquet or .csv)")
    parser.add_argument("--u0", type=float, default=None, help="profile amplitude u0")
    parser.add_argument("--lam", type=float, default=None,
                        help="profile decay length lambda (units of the central height)")
    parser.add_argument("--c", type=float, default=None, help="profile offset c")
    parser.add_argument("--profile-table", type=Path, default=None, metavar="TABLE",
                        help="a measured profile instead of --u0/--lam/--c: z_mm and u_mm_s "
                             "[, u_err_mm_s], or the profile.csv of `shearseg dem`")
    parser.add_argument("--velocity", choices=("mean", "mode"), default="mean",
                        help="with a `shearseg dem` profile.csv: mean or most likely velocity "
                             "per bin (default %(default)s)")
    parser.add_argument("--z-bottom-mm", type=float, required=True, metavar="MM",
                        help="bottom of the central region, mm")
    parser.add_argument("--z-top-mm", type=float, required=True, metavar="MM",
                        help="top of the central region, mm")
    parser.add_argument("--t-start-s", type=float, default=None, metavar="S",
                        help="leave out the field before this time, s: the first time at or "
                             "after it is the initial condition")
    parser.add_argument("--fit", default="s", metavar="P[,P]",
                        help="parameters to fit, from s, D, kappa (default %(default)s)")
    parser.add_argument("--flux", choices=("symmetric", "asymmetric"), default="symmetric",
                        help="flux shape (default %(default)s)")
    parser.add_argument("--s", dest="s_per_s", type=float, default=None, metavar="PER_S",
                        help="start (or fixed) segregation rate, 1/s (default: a scan)")
    parser.add_argument("--D", type=float, default=0.0,
                        help="start (or fixed) diffusivity, height^2/s (default 0)")
    parser.add_argument("--kappa", type=float, default=0.0,
                        help="start (or fixed) flux asymmetry in [0, 1) (default 0)")
    parser.add_argument("--cells", type=int, default=200,
                        help="model cells over the central region (default %(default)s)")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG",
                        help="write measured/model maps, residual and profiles")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


def run(args: argparse.Namespace) -> int:
    """Run the command (see ``shearseg fit-phi --help``)."""
    from ..cli import print_json
    from ..dem import profile_from_dem_table
    from ..errors import InputError
    from ..fields import fit_phi, read_field
    from ._common import check_output_file

    if args.plot is not None:
        check_output_file(args.plot, flag="--plot", suffixes=(".png",))
    # the library's messages name its parameters (u0, profile); these name the flags, and come
    # before any file is read
    exponential = [f for f, v in (("--u0", args.u0), ("--lam", args.lam), ("--c", args.c))
                   if v is not None]
    if args.profile_table is not None and exponential:
        raise InputError(f"--profile-table and {' '.join(exponential)}: give the velocity "
                         "profile one way only")
    if args.profile_table is None and len(exponential) != 3:
        missing = [f for f in ("--u0", "--lam", "--c") if f not in exponential]
        raise InputError(f"{' '.join(missing)}: the exponential profile needs u0, lam and c "
                         "(--u0, --lam, --c), or give --profile-table TABLE")
    table = read_field(args.field)
    profile = None
    if args.profile_table is not None:
        profile = profile_from_dem_table(args.profile_table, velocity=args.velocity,
                                         z_bottom_mm=args.z_bottom_mm, z_top_mm=args.z_top_mm)
        print(profile.report(), file=sys.stderr)
    kappa = args.kappa
    if args.flux == "asymmetric" and "kappa" in args.fit and kappa == 0.0:
        kappa = 0.1
    res = fit_phi(table, u0=args.u0, lam=args.lam, c=args.c, z_bottom_mm=args.z_bottom_mm,
                  z_top_mm=args.z_top_mm, fit=args.fit, flux=args.flux, s_per_s=args.s_per_s,
                  D=args.D, kappa=kappa, cells=args.cells, profile=profile,
                  t_start_s=args.t_start_s)
    if args.plot is not None:
        from ..plots import save_figure

        save_figure(res.plot(), args.plot)
    if args.json:
        print_json(res.to_dict())
    else:
        print(res.report())
    return 0 if res.success else 1
