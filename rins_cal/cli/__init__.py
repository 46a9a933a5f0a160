"""The ``rins-cal`` command line: simulate, calibrate, align and analyse a dual-axis rotational INS.

One module per command in this package; each exposes ``add_parser(subparsers)`` and
``run(args) -> int``. Only the module of the command being run is imported (``rins-cal
--help`` imports none of them), and each imports its heavy dependencies inside ``run``.

Errors in user input (:class:`rins_cal.config.InputError`) print a message naming the
file, the key and the fix, and exit with status 2; Ctrl-C exits with 130 and leaves no
half-written output (writers go through a temporary file). A closed standard output
(``rins-cal fit ... | head -2``) is normal: the files are still written, and the exit
status is that of the command.
"""
from __future__ import annotations

import argparse
import importlib
import io
import math
import os
import re
import sys

from ..config import InputError

__all__ = ["main", "COMMANDS", "build_parser"]

#: command name -> (module in this package, one-line summary for ``rins-cal --help``)
COMMANDS = {
    "run": ("run", "the whole flow on shipped defaults: fit, align, budget before/after"),
    "simulate": ("simulate", "simulate the turning IMU and write a dataset file"),
    "navigate": ("navigate", "strapdown navigation over a dataset: position error and TRMS"),
    "fit": ("fit", "calibrate: fit a calibration dataset on a GTSAM factor graph"),
    "design": ("design", "design calibration procedures against the mission's after-calibration error (CasADi)"),
    "align": ("align", "align a RINS dataset, static or moored (coarse + Kalman fine alignment)"),
    "budget": ("budget", "100 h TRMS error budget per source (paper Table 5), MC and covariance"),
    "sweep": ("sweep", "TRMS of a source over magnitudes or rotation schemes (paper Tables 6, 7)"),
    "report-jo2023": ("report", "regenerate docs/reproducing-jo2023.md (paper vs ours, with reasons)"),
    "import": ("importlog", "import a CSV/TSV/PSINS/HDF5 log into a dataset file, driven by a mapping TOML"),
    "export": ("export", "export a dataset to CSV or the PSINS [wm vm t] layout"),
    "allan": ("allan", "Allan deviation of the stops, IEEE Std 952 terms (Q, N, B, K) per axis"),
}

_DESCRIPTION = ("Simulate, calibrate, align and analyse a dual-axis rotational inertial navigation system "
                "(RINS). Run 'rins-cal COMMAND --help' for the options of a command.")


def _command_of(argv: list[str]) -> str | None:
    for a in argv:
        if a in COMMANDS:
            return a
        if not a.startswith("-"):
            return None
    return None


def build_parser(argv: list[str] | None = None, *, all_commands: bool = False) -> argparse.ArgumentParser:
    """The parser. Only the command named in ``argv`` gets its full options (its module is
    imported); the others are listed with their summary. ``all_commands`` builds them all."""
    parser = argparse.ArgumentParser(prog="rins-cal", description=_DESCRIPTION)
    parser.add_argument("--version", action="version", version=_version())
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    chosen = _command_of(list(argv or []))
    for name, (module, summary) in COMMANDS.items():
        if all_commands or name == chosen:
            mod = importlib.import_module(f".{module}", __name__)
            p = mod.add_parser(sub)
            p.set_defaults(_run=mod.run)
        else:
            sub.add_parser(name, help=summary, add_help=False)
    return parser


def _version() -> str:
    from .. import __version__
    return f"rins-cal {__version__}"


_NUMBER_LIST = re.compile(r"^-[0-9.][0-9eE.+-]*(,\s*[-+]?[0-9.][0-9eE.+-]*)*$")


def _join_negative_values(argv: list[str]) -> list[str]:
    """``--init-attitude -1,1,1`` -> ``--init-attitude=-1,1,1``: argparse takes a value that
    starts with '-' and is not a plain number for an option."""
    out: list[str] = []
    for a in argv:
        if out and _NUMBER_LIST.match(a) and out[-1].startswith("--") and "=" not in out[-1] and "," in a:
            out[-1] = f"{out[-1]}={a}"
        else:
            out.append(a)
    return out


def _check_finite(parser: argparse.ArgumentParser, args) -> None:
    """Refuse NaN and inf in any number option, naming the option (``--hours inf``)."""
    actions = []
    for a in parser._actions:
        if isinstance(a, argparse._SubParsersAction):
            sp = a.choices.get(getattr(args, "command", None))
            if sp is not None:
                actions += sp._actions
        else:
            actions.append(a)
    for a in actions:
        v = getattr(args, a.dest, None)
        vals = v if isinstance(v, list) else [v]
        for x in vals:
            if isinstance(x, float) and not math.isfinite(x):
                name = a.option_strings[-1] if a.option_strings else a.dest
                raise InputError(f"{name} must be a finite number, got {x}", key=name)


class _PipeSafe(io.TextIOBase):
    """Standard output that treats a closed pipe (``| head``) as normal: once the reader
    has gone, further output is dropped and the command carries on (its files are still
    written)."""

    def __init__(self, stream):
        self._s = stream
        self.closed_pipe = False

    def _gone(self):
        self.closed_pipe = True
        try:  # later writes by the interpreter (at exit) go nowhere instead of raising
            devnull = os.open(os.devnull, os.O_WRONLY)
            os.dup2(devnull, self._s.fileno())
            os.close(devnull)
        except (OSError, ValueError, io.UnsupportedOperation):
            pass

    def write(self, text):
        if self.closed_pipe:
            return len(text)
        try:
            return self._s.write(text)
        except BrokenPipeError:
            self._gone()
            return len(text)

    def flush(self):
        if self.closed_pipe:
            return
        try:
            self._s.flush()
        except BrokenPipeError:
            self._gone()

    def isatty(self):
        return self._s.isatty()

    def fileno(self):
        return self._s.fileno()

    @property
    def encoding(self):
        return self._s.encoding

    def writable(self):
        return True


def _quiet_dask() -> None:
    """Dask's own logging (dashboard ports, task tracebacks) stays out of the way; the
    command reports failures itself. ``RINS_CAL_DEBUG=1`` restores it."""
    if os.environ.get("RINS_CAL_DEBUG"):
        return
    import logging
    import warnings
    for name in ("distributed", "bokeh", "tornado"):
        logging.getLogger(name).setLevel(logging.CRITICAL)
    # the scheduler's HTTP server moves to a free port when 8787 is taken (two budgets at once)
    warnings.filterwarnings("ignore", message=r"Port \d+ is already in use", category=UserWarning)


def main(argv: list[str] | None = None) -> int:
    from .. import parallel
    parallel.mark_start()        # how idle the cores are over the start-up decides the forked workers
    argv = _join_negative_values(list(sys.argv[1:] if argv is None else argv))
    parser = build_parser(argv)
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    if getattr(args, "scheduler", "fork") not in ("fork", "local", "sync"):
        _quiet_dask()            # Dask is used (logging's import is 10-15 ms of every other command)
    wrapped = not isinstance(sys.stdout, _PipeSafe)
    if wrapped:
        saved, sys.stdout = sys.stdout, _PipeSafe(sys.stdout)
    try:
        _check_finite(parser, args)
        return int(args._run(args) or 0)
    except InputError as exc:
        print(f"rins-cal {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except MemoryError:
        print(f"rins-cal {args.command}: error: ran out of memory; make the job smaller (fewer --hours, a lower "
              f"--rate, fewer --runs)", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"rins-cal {args.command}: interrupted; no partial output was left", file=sys.stderr)
        return 130
    finally:
        if wrapped:
            sys.stdout.flush()
            sys.stdout = saved


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
