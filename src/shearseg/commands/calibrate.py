"""``shearseg calibrate``: calibrate the proxy height against measured height records."""

from __future__ import annotations

import argparse
import sys

NAME = "calibrate"
HELP = "calibrate V_p/(A rho_min), Delta rho/rho_min and s against height records H(t)"
ORDER = 70
DESCRIPTION = """\
Read height records (columns t_s,H_mm and optionally run; several files or runs are put on a
common time grid and averaged), extract H_min, the compaction dH (post-dilatancy peak to
minimum) and t_f, and calibrate the model's proxy height H~(t) = a I(eps, s t):

  --method paper  the paper's method: the zero contours of H_min - H~_min and dH - dH~ are
                  intersected (a root solve), then s matches t_f. With --tf the model's finite
                  re-segregation time equals TF (the paper's rule); without it, t_f is read
                  from the record (95 % recovery) and matched by the same criterion on H~.
  --method lsq    a least-squares fit of the whole record (from the dilatancy peak on), with
                  standard errors; with --fit-diffusion the diffusion coefficient D of the
                  finite-volume model is fitted too (slower: one solve per trial D), and
                  --plot-dir adds fig7b_late_time.png (finite-time vs diffusive model).

With --json prints a_mm, eps, s_per_s and their standard errors (a_mm_err, ...). When the zero
contours do not intersect in the scanned ranges the command says so, prints the closest point
and exits with status 1.
"""
EXAMPLES = """\
examples:
  shearseg calibrate heights.csv --json
  shearseg calibrate heights.csv --tf 700 --plot-dir figs/
  shearseg calibrate run*.csv --method lsq --json
  shearseg calibrate heights.csv --method lsq --fit-diffusion --plot-dir figs/
"""

def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Options of ``shearseg calibrate``."""
    parser.add_argument("heights", nargs="+", metavar="HEIGHTS.csv",
                        help="height record(s): t_s,H_mm[,run] (CSV or Parquet)")
    parser.add_argument("--method", choices=("paper", "lsq"), default="paper",
                        help="calibration method (default: %(default)s)")
    parser.add_argument("--tf", type=float, default=None, metavar="S",
                        help="measured re-segregation time, s (paper rule: model t_f = TF)")
    parser.add_argument("--a-range", type=float, nargs=2, default=(37.0, 44.0),
                        metavar=("LO", "HI"), help="scanned V_p/(A rho_min), mm (default 37 44)")
    parser.add_argument("--eps-range", type=float, nargs=2, default=(0.07, 0.26),
                        metavar=("LO", "HI"), help="scanned Delta rho/rho_min (default 0.07 0.26)")
    parser.add_argument("--phic", type=float, default=0.275, help="peak of the map (default 0.275)")
    parser.add_argument("--u0", type=float, default=0.866, help="profile u0 (default %(default)s)")
    parser.add_argument("--lam", type=float, default=0.205,
                        help="profile lambda (default %(default)s)")
    parser.add_argument("--c", type=float, default=0.134, help="profile c (default %(default)s)")
    parser.add_argument("--z0", type=float, default=0.5, help="initial interface (default 0.5)")
    parser.add_argument("--span", choices=("require", "intersect"), default="require",
                        help="runs of different time spans: error (require) or use the common "
                             "part (intersect)")
    parser.add_argument("--boot", type=int, default=200, metavar="N",
                        help="bootstrap replicas for the feature uncertainties (default 200)")
    parser.add_argument("--fit-diffusion", action="store_true",
                        help="with --method lsq: fit the diffusion coefficient D as well")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--plot-dir", metavar="DIR", default=None,
                        help="write fig2a_heights.png, fig6_calibration_contours.png, "
                             "fig7_height_comparison.png")


def run(args: argparse.Namespace) -> int:
    """Run the command (see ``shearseg calibrate --help``)."""
    from pathlib import Path

    import numpy as np

    from ..calibrate import (
        LsqCalibration,
        PaperCalibration,
        ProxyModel,
        TfRule,
        calibrate_paper,
        compare_late_time,
        contour_maps,
        fit_heights,
        fit_heights_diffusive,
    )
    from ..cli import print_json
    from ..errors import InputError
    from ..heights import read_heights
    from ..model import ExponentialProfile

    if args.boot < 0:
        raise InputError(f"--boot = {args.boot}: expected an integer >= 0")
    if args.fit_diffusion and args.method != "lsq":
        raise InputError("--fit-diffusion needs --method lsq")
    records = read_heights(args.heights)
    ens = records.ensemble(span=args.span)
    feats = ens.features(n_boot=args.boot)
    model = ProxyModel(ExponentialProfile(u0=args.u0, lam=args.lam, c=args.c), z0=args.z0,
                       phi_c=args.phic)
    cov = feats.cov
    if args.tf is not None:
        t_f = args.tf
        rule: TfRule = "model"
        if cov is not None:
            cov = cov.copy()
            cov[2, :] = cov[:, 2] = 0.0  # a given t_f carries no uncertainty here
    else:
        t_f, rule = feats.t_f_s, "recovery"
        if not np.isfinite(t_f):
            raise InputError(f"{args.heights[0]}: the record never recovers 95 % of its rise; "
                             "give the re-segregation time with --tf")
    paper = calibrate_paper(feats.H_min_mm, feats.dH_mm, t_f, cov=cov, tf_rule=rule,
                            model=model, a_range_mm=tuple(args.a_range),
                            eps_range=tuple(args.eps_range))
    result: PaperCalibration | LsqCalibration = paper
    if args.method == "lsq":
        p0 = (paper.a_mm, paper.eps, paper.s_per_s) if paper.found else None
        if args.fit_diffusion:
            result = fit_heights_diffusive(ens.t_s, ens.mean_mm, model=model, features=feats)
        else:
            result = fit_heights(ens.t_s, ens.mean_mm, p0=p0, model=model, features=feats)
    out = {**result.to_dict(), "features": feats.to_dict(), "runs": ens.n_runs}
    if args.plot_dir:
        from ..plots import (
            plot_calibration_contours,
            plot_height_comparison,
            plot_height_records,
            save_figure,
        )

        d = Path(args.plot_dir)
        save_figure(plot_height_records(ens).figure, d / "fig2a_heights.png")
        maps = contour_maps(feats.H_min_mm, feats.dH_mm, model=model,
                            a_range_mm=tuple(args.a_range), eps_range=tuple(args.eps_range))
        pt = (paper.a_mm, paper.eps) if paper.found else None
        save_figure(plot_calibration_contours(maps, point=pt).figure,
                    d / "fig6_calibration_contours.png")
        if np.isfinite(result.a_mm):
            H_model = model.proxy(ens.t_s, result.a_mm, result.eps, result.s_per_s)
            save_figure(plot_height_comparison(ens.t_s, ens.mean_mm, ens.t_s, H_model).figure,
                        d / "fig7_height_comparison.png")
        if isinstance(result, LsqCalibration) and result.diffusion_fitted:
            late = compare_late_time(result.a_mm, result.eps, result.s_per_s,
                                     result.diffusion_per_s, model=model,
                                     t_end_s=float(ens.t_s[-1]))
            out["late_time"] = late.to_dict()
            save_figure(late.plot(t_s=ens.t_s, H_mm=ens.mean_mm).figure,
                        d / "fig7b_late_time.png")
    if args.json:
        print_json(out)
    else:
        print(feats.report())
        print(result.report())
    if args.method == "paper" and not paper.found:
        print(f"shearseg calibrate: no calibration: {paper.message}", file=sys.stderr)
        return 1
    return 0
