"""Trim a LAMMPS text dump for the test data: every N-th snapshot, fewer digits, gzip.

Usage: python scripts/lammps/trim_dump.py dump.shear OUT.dump.gz [--every 10] [--digits 5]
       [--drop vy] [--max-snapshots N]

Positions keep ``--digits`` significant digits (5: 1e-5 of the 0.1 m box, 1 micrometre),
velocities the same; the volume split does not care, the segregation is unchanged.
``--drop`` leaves out columns that ``shearseg dem`` does not read (``vy``, the velocity across
the cell, for a shear along x with z vertical).
"""

from __future__ import annotations

import argparse
import gzip

from shearseg.dem import iter_snapshots


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dump")
    p.add_argument("out")
    p.add_argument("--every", type=int, default=10)
    p.add_argument("--digits", type=int, default=5)
    p.add_argument("--drop", default="", help="comma-separated columns to leave out")
    p.add_argument("--max-snapshots", type=int, default=None,
                   help="stop after this many snapshots of the input")
    a = p.parse_args()
    drop = {c.strip() for c in a.drop.split(",") if c.strip()}
    fmt = f"%.{a.digits}g"
    with gzip.open(a.out, "wt", compresslevel=9) as out:
        for i, s in enumerate(iter_snapshots([a.dump])):
            if a.max_snapshots is not None and i >= a.max_snapshots:
                break
            if i % a.every:
                continue
            if s.time is not None:
                out.write(f"ITEM: TIME\n{s.time!r}\n")
            out.write(f"ITEM: TIMESTEP\n{s.timestep}\nITEM: NUMBER OF ATOMS\n{s.n_atoms}\n")
            out.write(f"ITEM: BOX BOUNDS {' '.join(s.boundary)}\n")
            for lo, hi in zip(s.box_lo, s.box_hi, strict=True):
                out.write(f"{float(lo)!r} {float(hi)!r}\n")
            keep = [j for j, c in enumerate(s.columns) if c not in drop]
            out.write("ITEM: ATOMS " + " ".join(s.columns[j] for j in keep) + "\n")
            ints = {s.columns.index(c) for c in ("id", "type") if c in s.columns}
            for row in s.data:
                out.write(" ".join(str(int(row[j])) if j in ints else fmt % row[j]
                                   for j in keep) + "\n")


if __name__ == "__main__":
    main()
