"""The ``shearseg`` command: a thin layer over the library.

Each subcommand lives in its own module in :mod:`shearseg.commands` and defines

``NAME`` (str), ``HELP`` (one line), ``ORDER`` (int, position in ``--help``),
``add_arguments(parser)`` and ``run(args) -> int``.

Modules are discovered automatically, so adding a command touches no other file. Exit codes:
0 ok, 1 failed (a fit that did not converge, an I/O failure), 2 bad usage or bad input.
Logs go to stderr; results go to files or to stdout as JSON.
"""

from __future__ import annotations

import argparse
import importlib
import json
import logging
import pkgutil
import sys
from collections.abc import Sequence
from types import ModuleType
from typing import Any

from . import __version__, commands
from .errors import InputError, ShearsegError

__all__ = ["main", "build_parser", "print_json"]

log = logging.getLogger("shearseg")


def _command_modules() -> list[ModuleType]:
    mods = []
    for info in pkgutil.iter_modules(commands.__path__):
        if info.name.startswith("_"):
            continue
        mods.append(importlib.import_module(f"{commands.__name__}.{info.name}"))
    return sorted(mods, key=lambda m: (getattr(m, "ORDER", 100), m.NAME))


def build_parser() -> argparse.ArgumentParser:
    """The full argument parser (all subcommands)."""
    parser = argparse.ArgumentParser(
        prog="shearseg",
        description="Shear-driven size segregation: model, experiment analysis, comparison.",
        epilog="Run `shearseg COMMAND --help` for the options and examples of each command.",
    )
    parser.add_argument("--version", action="version", version=f"shearseg {__version__}")
    parser.add_argument("-v", "--verbose", action="count", default=0, help="more log output")
    parser.add_argument("-q", "--quiet", action="store_true", help="only warnings and errors")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for mod in _command_modules():
        p = sub.add_parser(
            mod.NAME,
            help=mod.HELP,
            description=getattr(mod, "DESCRIPTION", mod.HELP),
            epilog=getattr(mod, "EXAMPLES", None),
            formatter_class=argparse.RawDescriptionHelpFormatter,
        )
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


def print_json(obj: Any) -> None:
    """Print one JSON object to stdout (NaN written as null, so the output is strict JSON)."""
    print(json.dumps(_clean(obj), indent=2, sort_keys=False))


def _clean(obj: Any) -> Any:
    import math

    import numpy as np

    if isinstance(obj, dict):
        return {str(k): _clean(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_clean(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _clean(obj.tolist())
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float) and not math.isfinite(obj):
        return None
    return obj


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``shearseg`` console script; returns the exit code."""
    parser = build_parser()
    args = parser.parse_args(argv)
    level = logging.WARNING if args.quiet else (logging.DEBUG if args.verbose else logging.INFO)
    logging.basicConfig(level=level, format="shearseg: %(message)s", stream=sys.stderr)
    if not getattr(args, "_run", None):
        parser.print_help(sys.stderr)
        return 2
    try:
        return int(args._run(args) or 0)
    except InputError as exc:
        print(f"shearseg {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except ShearsegError as exc:
        print(f"shearseg {args.command}: failed: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print(f"shearseg {args.command}: interrupted", file=sys.stderr)
        return 130
    except SystemError as exc:
        # Ctrl-C while a compiled function runs (a numba dispatcher loading its cache) comes out
        # as "SystemError: ... returned a result with an exception set", caused by the
        # KeyboardInterrupt: still an interruption (exit 130), not a crash
        if not _caused_by_interrupt(exc):
            raise
        print(f"shearseg {args.command}: interrupted", file=sys.stderr)
        return 130


def _caused_by_interrupt(exc: BaseException) -> bool:
    """True when a KeyboardInterrupt is among the causes or contexts of ``exc``."""
    seen: set[int] = set()
    cur: BaseException | None = exc
    while cur is not None and id(cur) not in seen:
        if isinstance(cur, KeyboardInterrupt):
            return True
        seen.add(id(cur))
        cur = cur.__cause__ or cur.__context__
    return False


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
