"""The command lines' shared face: misuse and unusable files as one line and exit code 2, the flags several
commands take, and a quiet Ctrl-C while a command is still loading.

Every entry point (reproduce.py, analysis.py, locomotion.py, bench.py) imports numeric_platform first, then
this module (which loads no numpy and nothing of the package at import), then `stop_quietly_while_starting`
before the heavy imports. Start reading at `one_line_error`.
"""
from __future__ import annotations

import argparse
import os
import signal
import sys

FORMATS = ("png", "pdf", "svg")  # --format of the figures (analysis.py) and the pictures (reproduce.py --show)


class UsageError(Exception):
    """Command-line misuse: reported as one line, exit code 2."""


class Parser(argparse.ArgumentParser):
    def error(self, message):  # one line instead of usage + message
        raise UsageError(message)


def refuse_broken(rules, error: type[Exception] = UsageError) -> None:
    """Raise `error(refusal)` for the first (holds, refusal) of `rules` that does not hold (a command's flag rules,
    each written as one `yield`, in the order they are checked)."""
    for holds, refusal in rules:
        if not holds:
            raise error(refusal)


def one_line_error(program: str, error: Exception) -> int:
    """Report misuse or an unusable file as `PROGRAM: error: ...` on one line; the exit code (2)."""
    named = isinstance(error, OSError) and error.filename
    message = f"{error.filename}: {error.strerror or error}" if named else str(error)
    print(f"{program}: error: {' '.join(message.split())}", file=sys.stderr)
    return 2


def stop_quietly_while_starting(program: str) -> None:
    """Ctrl-C while the modules load: one line and exit code 130, no traceback (`main` restores the default)."""
    signal.signal(signal.SIGINT, lambda signum, frame: (print(f"{program}: stopped by Ctrl-C while starting; "
                                                              "nothing was written", file=sys.stderr), os._exit(130)))


def simulator_notice() -> None:
    """The one line every command prints (on stderr) when the installed MuJoCo is not the authors'."""
    import numeric_platform
    notice = numeric_platform.simulator_notice()
    if notice:
        print(notice, file=sys.stderr, flush=True)


### Flags several commands take

def add_execution_flags(p: argparse.ArgumentParser) -> None:
    """--workers, --scheduler and --quiet: where learning tasks run, and whether progress is printed."""
    from execution import MAX_WORKERS  # here: analysis.py uses this module without loading the experiment
    p.add_argument("--workers", type=int, default=os.cpu_count(), metavar="N",
                   help=f"learning processes, 1..{MAX_WORKERS} (default: all {os.cpu_count()} cores); results do "
                        f"not depend on it")
    p.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run learning tasks on this Dask scheduler instead, tcp://HOST:PORT (needs the extra "
                        "'distributed')")
    p.add_argument("--quiet", action="store_true", help="no progress lines")


def add_out_flag(p: argparse.ArgumentParser, default: str | None, help: str) -> None:
    p.add_argument("--out", default=default, metavar="DIR", help=help)


def out_folder(out: str | None, default: str | None = None) -> str | None:
    """The folder --out names (`default` without the flag): UsageError, before any work, for an empty name or
    a path that exists and is not a folder."""
    if out is None:
        return default
    if not out.strip():
        raise UsageError("--out is empty: name a folder")
    if os.path.exists(out) and not os.path.isdir(out):
        raise UsageError(f"--out {out} exists and is not a folder")
    return out


def add_continue_flags(p: argparse.ArgumentParser, resume: str) -> None:
    """--resume (its help: `resume`) and --allow-version-change: continuing a file made before."""
    p.add_argument("--resume", action="store_true", help=resume)
    p.add_argument("--allow-version-change", action="store_true",
                   help="continue a file made with other versions of python, numpy, scipy or mujoco, or on another "
                        "numeric platform (recorded in its file as meta 'version_changes'; results may then differ "
                        "from an uninterrupted run's)")


def executor_from(args):
    """execution.executor_for from the command line's --workers and --scheduler (misuse: UsageError)."""
    from execution import executor_for
    try:
        return executor_for(args.workers, args.scheduler)
    except ValueError as error:
        raise UsageError(str(error)) from None
