"""``shearseg dem``: phi(z, t), nu(z, t), the velocity profile and H(t) from a DEM dump."""

from __future__ import annotations

import argparse
from pathlib import Path

NAME = "dem"
HELP = "coarse-grain LAMMPS/LIGGGHTS dumps into phi(z,t), nu(z,t), u(z) and H(t)"
ORDER = 70
DESCRIPTION = """\
Read LAMMPS/LIGGGHTS text dumps (ITEM: TIMESTEP / NUMBER OF ATOMS / BOX BOUNDS / ATOMS with
the columns in any order; gzip or plain; several files, or one file of many snapshots), one
snapshot at a time, and write to --out:

  phi.parquet   t_s, z_mm, phi, nu, solid_mm3: small-particle fraction of the solid volume and
                packing fraction per depth bin, each sphere's volume split exactly among the
                bins it crosses (spherical caps), so the solid volume is conserved to round-off
  profile.csv   per depth bin and species (S, L, all): mean and most likely velocity along the
                shear axis, with standard errors, mm/s
  heights.csv   t_s, H_mm: lower face of the top plate (--top-types) or the bed surface
  summary.json  counts, diameters, volume conservation, skipped snapshots, the exponential fit
  --tracks F    optionally, the bed spheres as a tracks table for `shearseg profile` (1 px =
                1 mm, 1 frame = 1 s, frame = snapshot index, t_s the snapshot's time)

Heights z_mm are measured from the top of the bottom plate (--bottom-types), else from the
box's lower bound. The velocity profile is fitted (u = u0 exp(-z/lam) + c, as `shearseg
profile` does) over the central region, by default one large diameter away from both plates.
A truncated last snapshot is skipped and reported; any other malformed snapshot is an error
naming the file and the snapshot."""
EXAMPLES = """\
examples:
  shearseg dem dump.shear.gz --timestep 1.5e-5 --small-types 1 --large-types 2 \\
      --bottom-types 3 --top-types 4 --units m --bin-mm 1.5 --out dem_out
  shearseg dem run*.dump --d-split-mm 4.5 --bottom-types 3 --units mm --out dem_out --json
"""

FLAG_NAMES = {"timestep_s": "--timestep", "length_unit": "--units",
              "exclude_before_s": "--exclude-before"}


def _types(text: str) -> list[int]:
    try:
        return [int(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected comma-separated atom types "
                                         "(integers)") from None


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dumps", nargs="+", type=Path, metavar="DUMP",
                        help="dump files (plain or gzip), in time order")
    parser.add_argument("--out", type=Path, required=True, metavar="DIR",
                        help="output folder")
    time = parser.add_argument_group("time")
    time.add_argument("--timestep", type=float, dest="timestep_s", metavar="S",
                      help="seconds per simulation step (default: the dump's ITEM: TIME)")
    kinds = parser.add_argument_group("particles")
    kinds.add_argument("--small-types", type=_types, default=None, metavar="T,...",
                       help="atom types of the small spheres")
    kinds.add_argument("--large-types", type=_types, default=None, metavar="T,...",
                       help="atom types of the large spheres")
    kinds.add_argument("--d-split-mm", type=float, default=None, metavar="MM",
                       help="instead of small/large types: bed spheres thinner than this are "
                            "small, mm")
    kinds.add_argument("--bottom-types", type=_types, default=None, metavar="T,...",
                       help="atom types of the moving bottom plate")
    kinds.add_argument("--top-types", type=_types, default=None, metavar="T,...",
                       help="atom types of the top plate (H from its lower face)")
    kinds.add_argument("--ignore-types", type=_types, default=None, metavar="T,...",
                       help="atom types to leave out")
    geo = parser.add_argument_group("geometry and bins")
    geo.add_argument("--shear-axis", choices=("x", "y", "z"), default="x",
                     help="direction of the plate's motion (default %(default)s)")
    geo.add_argument("--vertical-axis", choices=("x", "y", "z"), default="z",
                     help="upward vertical (default %(default)s)")
    geo.add_argument("--units", dest="length_unit", choices=("m", "mm"), default="m",
                     help="length unit of the dump: m (LAMMPS units si) or mm "
                          "(default %(default)s)")
    geo.add_argument("--bin-mm", type=float, default=1.0, help="depth-bin thickness, mm "
                     "(default %(default)s)")
    geo.add_argument("--z-origin-mm", type=float, default=None, metavar="MM",
                     help="height of z = 0 in the dump's frame, mm (default: top of the bottom "
                          "plate)")
    prof = parser.add_argument_group("velocity profile")
    prof.add_argument("--exclude-before", type=float, dest="exclude_before_s", default=0.0,
                      metavar="S", help="leave out velocities before this time, s (default 0)")
    prof.add_argument("--z-bottom-mm", type=float, default=None, metavar="MM",
                      help="bottom of the central region for the exponential fit (default: "
                           "one large diameter)")
    prof.add_argument("--z-top-mm", type=float, default=None, metavar="MM",
                      help="top of the central region (default: median H minus one large "
                           "diameter)")
    parser.add_argument("--tracks", type=Path, dest="tracks_path", default=None,
                        metavar="PARQUET",
                        help="also write the bed spheres as a tracks table for `shearseg "
                             "profile` (1 px = 1 mm, 1 frame = 1 s)")
    parser.add_argument("--plot", type=Path, default=None, metavar="PNG",
                        help="write the space-time map of phi")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def run(args: argparse.Namespace) -> int:
    """Run the command (see ``shearseg dem --help``)."""
    import json

    from .._io import write_text
    from ..cli import print_json
    from ..dem import coarse_grain, fit_dem_profile, plot_field
    from ..errors import FitError
    from ._common import check_output_dir, check_output_file, progress_wanted

    out = check_output_dir(args.out)
    if args.plot is not None:
        check_output_file(args.plot, flag="--plot", suffixes=(".png",))
    if args.tracks_path is not None:
        check_output_file(args.tracks_path, flag="--tracks", suffixes=(".parquet",))
    res = coarse_grain(
        args.dumps, timestep_s=args.timestep_s, small_types=args.small_types,
        large_types=args.large_types, bottom_types=args.bottom_types, top_types=args.top_types,
        ignore_types=args.ignore_types, d_split_mm=args.d_split_mm, shear_axis=args.shear_axis,
        vertical_axis=args.vertical_axis, bin_mm=args.bin_mm, length_unit=args.length_unit,
        exclude_before_s=args.exclude_before_s, z_origin_mm=args.z_origin_mm,
        progress=progress_wanted(args), tracks_path=args.tracks_path)
    paths = res.save(out)
    summary = res.to_dict()
    zb = res.d_large_mm if args.z_bottom_mm is None else args.z_bottom_mm
    zt = (float(res.heights["H_mm"].median()) - res.d_large_mm if args.z_top_mm is None
          else args.z_top_mm)
    try:
        fit = fit_dem_profile(res.profile, z_bottom_mm=zb, z_top_mm=zt)
        summary["profile_fit"] = {"z_bottom_mm": zb, "z_top_mm": zt, "u0": fit.u0,
                                  "u0_err": fit.u0_err, "lam": fit.lam, "lam_err": fit.lam_err,
                                  "c": fit.c, "c_err": fit.c_err,
                                  "u_scale_mm_s": fit.u0_mm_s + fit.c_mm_s,
                                  "lam_mm": fit.lam_mm, "success": fit.success}
    except FitError as exc:
        summary["profile_fit"] = {"z_bottom_mm": zb, "z_top_mm": zt, "success": False,
                                  "message": str(exc)}
    write_text(paths["summary"], json.dumps(summary, indent=2, sort_keys=True) + "\n")
    if args.plot is not None:
        from ..plots import save_figure

        ax = plot_field(res.phi)
        save_figure(ax.figure, args.plot)
    if args.json:
        print_json(summary)
    else:
        print(res.report())
        pf = summary["profile_fit"]
        if pf.get("success"):
            print(f"  profile fit over {zb:.3g} .. {zt:.3g} mm: u0 = {pf['u0']:.4f}, "
                  f"lam = {pf['lam']:.4f}, c = {pf['c']:.4f}")
        else:
            print(f"  profile fit failed: {pf.get('message', '')}")
            print(f"  (a flow whose u(z) is not the paper's exponential, such as a chute, is "
                  f"fitted on its measured profile: shearseg fit-phi {paths['phi']} "
                  f"--profile-table {paths['profile']} --z-bottom-mm ... --z-top-mm ...)")
        print(f"  wrote {', '.join(str(p) for p in paths.values())}")
    return 0
