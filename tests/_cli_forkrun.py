"""Run many ``python -m shearseg ARGV`` cases, each in a fresh process forked from one warm one.

Used by ``test_cli_bad_input.py``. A fresh interpreter spends 1-2 s of CPU importing numpy,
pandas, scipy, lmfit and matplotlib before a bad invocation is even parsed, which made that list
of cases the slowest fixture of the suite. Here one interpreter imports the command modules and
those libraries once, then forks a child per case. The child runs ``shearseg`` exactly as
``python -m shearseg`` does (``runpy`` with ``run_name="__main__"``, ``sys.argv`` as the
interpreter sets it), with its own working folder, stdin from /dev/null and stdout/stderr to
files; an uncaught exception is printed by ``sys.excepthook`` and gives exit status 1, as the
interpreter would. ``test_cli_bad_input.test_forked_run_is_the_real_interpreters`` checks the
outcome against a real ``python -m shearseg`` subprocess.

Protocol: a JSON list of ``{"id", "argv", "cwd", "io"}`` on stdin (``io``: a folder for the
captured streams), a JSON object ``{id: [returncode, stdout, stderr]}`` on stdout.
"""

from __future__ import annotations

import importlib
import json
import os
import runpy
import signal
import sys
import time

#: imported once in the parent: the command modules (via the parser) and the libraries that the
#: commands import on first use. Only a saving: a child imports whatever else it needs itself.
PRELOAD = ("numpy", "pandas", "scipy.optimize", "scipy.stats", "scipy.interpolate", "lmfit",
           "matplotlib.pyplot", "numba", "shearseg.model", "shearseg.packing",
           "shearseg.calibrate", "shearseg.profile", "shearseg.concentration", "shearseg.dem",
           "shearseg.experiment", "shearseg.imaging.io", "shearseg.imaging.track")


def _preload() -> None:
    from shearseg import cli

    cli.build_parser()
    for name in PRELOAD:
        importlib.import_module(name)


def _child(case: dict) -> None:
    """In the forked process: run one case and leave with its exit status (never returns)."""
    code = 1
    try:
        os.chdir(case["cwd"])
        for fd, name, flags in ((0, os.devnull, os.O_RDONLY),
                                (1, f"{case['io']}/{case['id']}.out", os.O_WRONLY | os.O_CREAT),
                                (2, f"{case['io']}/{case['id']}.err", os.O_WRONLY | os.O_CREAT)):
            new = os.open(name, flags, 0o644)
            os.dup2(new, fd)
            os.close(new)
        sys.argv = ["-m", *case["argv"]]  # runpy puts the module's path in sys.argv[0]
        try:
            runpy.run_module("shearseg", run_name="__main__", alter_sys=True)
            code = 0
        except SystemExit as exc:
            if exc.code is None:
                code = 0
            elif isinstance(exc.code, int):
                code = exc.code
            else:  # sys.exit("message"): printed to stderr, status 1, as the interpreter does
                print(exc.code, file=sys.stderr)
                code = 1
        except BaseException:
            sys.excepthook(*sys.exc_info())
            code = 1
        for stream in (sys.stdout, sys.stderr):
            try:
                stream.flush()
            except Exception:  # a closed stream: nothing left to write
                pass
    finally:
        os._exit(code)


def main() -> int:
    cases = json.load(sys.stdin)
    workers = max(1, int(os.environ.get("SHEARSEG_FORKRUN_WORKERS", "2")))
    timeout_s = float(os.environ.get("SHEARSEG_FORKRUN_TIMEOUT_S", "120"))
    _preload()
    sys.stdout.flush()
    sys.stderr.flush()
    todo = list(cases)
    running: dict[int, tuple[dict, float]] = {}
    codes: dict[str, int] = {}
    while todo or running:
        while todo and len(running) < workers:
            case = todo.pop(0)
            pid = os.fork()
            if pid == 0:
                _child(case)
            running[pid] = (case, time.monotonic())
        pid, status = os.waitpid(-1, os.WNOHANG)
        if pid == 0:
            now = time.monotonic()
            for p, (_case, t0) in running.items():
                if now - t0 > timeout_s:
                    os.kill(p, signal.SIGKILL)
            time.sleep(0.005)
            continue
        case, t0 = running.pop(pid)
        if os.WIFSIGNALED(status):
            codes[case["id"]] = -os.WTERMSIG(status)
        else:
            codes[case["id"]] = os.WEXITSTATUS(status)
    out = {}
    for case in cases:
        streams = []
        for suffix in ("out", "err"):
            path = f"{case['io']}/{case['id']}.{suffix}"
            with open(path, encoding="utf-8", errors="replace") as f:
                streams.append(f.read())
        out[case["id"]] = [codes[case["id"]], *streams]
    json.dump(out, sys.stdout)
    return 0


if __name__ == "__main__":
    sys.exit(main())
