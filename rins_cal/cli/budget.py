"""``rins-cal budget``: the 100 h TRMS error budget (the paper's Table 5), Monte Carlo and covariance."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ..config import InputError
from .common import (Progress, add_scenario_options, add_size_override, check_budget_size, check_plot_folder,
                     scenario_from_args)

EPILOG = """\
Rows: each error source alone (names as in the paper's Table 5: gyro_bias, gyro_scale_factor,
gyro_misalignment, gyro_random_walk, thermal_gradient, geomagnetic, accel_bias,
accel_scale_factor, accel_misalignment, initial_attitude) and 'all' together.
TRMS = sqrt(time mean of dN^2 + dE^2); MC +- its standard error (delta method); cov = exact.
w% = share of the sum of the rows' TRMS (the paper's "weight"); var% = share of the sum of TRMS^2.

examples:
  rins-cal budget
  rins-cal budget --json budget.json --csv budget.csv --plot figures/
  rins-cal budget --source geomagnetic initial_attitude --latitude 45 --runs 200
  rins-cal budget --init-attitude 0.02,0.02,0.084        # after-alignment row (mil, E,N,U)
  rins-cal budget --calibration residual.json             # after-calibration rows
"""


def add_common_run_options(p) -> None:
    """Options shared by ``budget`` and ``sweep``."""
    add_scenario_options(p)
    p.add_argument("--runs", type=int, help="Monte Carlo runs (default: the scenario's, 50 for jo2023)")
    p.add_argument("--json", metavar="FILE", help="write the result as JSON ('-' for standard output)")
    p.add_argument("--csv", metavar="FILE", help="write the result as CSV ('-' for standard output)")
    p.add_argument("--plot", metavar="DIR", help="write figures (PNG and SVG) into DIR (created if missing)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    g = p.add_argument_group("execution")
    g.add_argument("--scheduler", default="fork",
                   help="'fork' (default: worker processes forked from this one once the engine is built, "
                        "sharing the tasks with it; a pool of threads where fork is unavailable), 'local' (a pool "
                        "of threads in this process, no Dask), 'dask' (a Dask local cluster "
                        "of threads), 'processes' (a Dask local cluster of worker processes), 'sync' "
                        "(one task after another), or the address of a running Dask scheduler like "
                        "tcp://host:8786 (see docs/budget.md, 'Beyond one machine')")
    g.add_argument("--workers", type=int, help="local threads or processes, this one included with 'fork' (default: "
                                               "the number of cores; ignored with a scheduler address)")
    g.add_argument("--runs-per-task", type=int, default=10,
                   help="Monte Carlo runs per task (default 10; does not change the numbers)")
    g.add_argument("--output-step", type=float, default=60.0, help="time step of the error histories, s (default 60)")
    g.add_argument("--cache", metavar="DIR",
                   help="keep finished rows in DIR, and in DIR/engines what the engine computes from the "
                        "scenario alone, read back by the next command (default $XDG_CACHE_HOME/rins-cal/rows, "
                        "i.e. ~/.cache/rins-cal/rows)")
    g.add_argument("--no-cache", action="store_true",
                   help="do not keep finished rows, nor what the engine computes from the scenario alone")
    g.add_argument("--resume", action="store_true",
                   help="reuse the rows an earlier (e.g. interrupted) run finished with identical inputs")
    g.add_argument("--progress", action="store_true", help="show progress even when stderr is not a terminal")
    g.add_argument("--quiet", action="store_true", help="no progress display")
    add_size_override(g)


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("budget", help="100 h TRMS error budget per source (paper Table 5), MC and covariance",
                       description="The TRMS horizontal position error of each error source alone and of all "
                                   "together, by Monte Carlo (seeded, on Dask) and by exact covariance, with the "
                                   "paper's Table 5 beside it.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--source", nargs="+", metavar="NAME",
                   help="only these rows (source names, or 'all'); default: every source and all")
    add_common_run_options(p)
    g = p.add_argument_group("after calibration / alignment")
    g.add_argument("--calibration", metavar="FILE",
                   help="residual parameter covariance after a calibration: a rins-cal calibration file, or "
                        "JSON {\"param_cov\": 45x45, SI, layout rins_cal.sensors.PARAM_BLOCKS}")
    g.add_argument("--init-attitude", metavar="SIGMA_E,SIGMA_N,SIGMA_U",
                   help="initial attitude 1-sigma after alignment, mil (NATO), east and north tilt and heading")
    return p


def _plots():
    """matplotlib is imported only when figures are asked for (it costs ~0.7 s)."""
    from .. import plots
    return plots


def _figure_job(fn, args, kw):
    return fn(*args, **kw)


def draw_figures(jobs: list, workers: int | None = None) -> list:
    """Run figure jobs ``(function, args, kwargs)`` (each returns the files it wrote) in
    worker processes forked from this one, one figure a task (a figure costs about a
    second of text layout in matplotlib; the default budget draws 13, with --calibration
    26), or here when fork is unavailable or there is one worker (``--scheduler sync``:
    everything in this process); files in job order."""
    from ..parallel import TaskRunner, _can_fork, default_workers

    workers = workers or default_workers()
    if workers < 2 or len(jobs) < 2 or not _can_fork():
        return [p for fn, a, kw in jobs for p in fn(*a, **kw)]
    out: list = [None] * len(jobs)
    with TaskRunner("fork", workers) as tr:
        for i, files in tr.run(_figure_job, jobs):
            out[i] = files
    return [p for files in out for p in files]


def default_cache_dir() -> Path:
    from ..caches import cache_dir
    return cache_dir()


def parse_triple(text: str, key: str) -> list[float]:
    parts = [s.strip() for s in str(text).split(",")]
    try:
        vals = [float(s) for s in parts]
    except ValueError:
        vals = []
    if len(vals) != 3:
        raise InputError(f"{text!r} is not three numbers separated by commas", key=key,
                         fix="write e.g. --init-attitude 0.05,0.05,0.1")
    return vals


class RunContext:
    """The pieces every budget-like command needs: outputs checked up front, cache, progress."""

    def __init__(self, args, figure_stems=None, *, n_cases: int | None = None, duration: float | None = None):
        from ..outputs import check_folder, check_outputs

        self.args = args
        if args.runs is not None and args.runs < 1:
            raise InputError(f"--runs must be at least 1, got {args.runs}", key="--runs")
        if args.workers is not None and args.workers < 1:
            raise InputError(f"--workers must be at least 1, got {args.workers}", key="--workers")
        if args.runs_per_task < 1:
            raise InputError(f"--runs-per-task must be at least 1, got {args.runs_per_task}", key="--runs-per-task")
        if not args.output_step > 0:
            raise InputError(f"--output-step must be positive, got {args.output_step}", key="--output-step")
        if args.json == "-" and args.csv == "-":
            raise InputError("--json and --csv cannot both go to standard output", key="--csv")
        if n_cases is not None and duration is not None:
            check_budget_size(args, n_cases, duration)
        check_outputs([args.json], args.force, key="--json")
        check_outputs([args.csv], args.force, key="--csv")
        self.plot_dir = None
        if args.plot:
            self.plot_dir = check_plot_folder(args.plot)
            if figure_stems is not None and not args.force:
                for stem in figure_stems(self.plot_dir):
                    for f in _plots().figure_paths(stem):
                        if f.exists():
                            raise InputError("figure file exists", source=f,
                                             fix="choose another --plot folder, or pass --force to replace it")
        self.cache = None
        if args.resume and args.no_cache:
            raise InputError("--resume needs the cache; drop --no-cache", key="--resume")
        if not args.no_cache:
            from ..budget import ResultCache
            if args.cache:
                check_folder(args.cache, what="cache folder", key="--cache", create=True)
            self.cache = ResultCache(Path(args.cache) if args.cache else default_cache_dir() / "rows")
        enabled = False if args.quiet else (True if args.progress else None)
        self.progress = Progress(args.command, enabled=enabled)

    def runner(self):
        from ..parallel import TaskRunner
        return TaskRunner(self.args.scheduler, self.args.workers)

    def write(self, result, text_table: str, figures) -> None:
        from ..outputs import atomic_write_text, ensure_dir

        a = self.args
        if a.json:
            if a.json == "-":
                sys.stdout.write(result.to_json())
            else:
                atomic_write_text(a.json, result.to_json())
        if a.csv:
            if a.csv == "-":
                sys.stdout.write(result.to_csv())
            else:
                atomic_write_text(a.csv, result.to_csv())
        if "-" not in (a.json, a.csv):
            sys.stdout.write(text_table)
        sys.stdout.flush()
        written = []
        if self.plot_dir is not None:
            ensure_dir(self.plot_dir, "figure folder")
            written = figures(self.plot_dir)
        info = [f"wrote {p}" for p in (a.json, a.csv) if p and p != "-"]
        if written:
            info.append(f"wrote {len(written)} figure files into {self.plot_dir}")
        for line in info:
            print(line, file=sys.stderr)
        if self.cache is not None:
            self.cache.prune()


def run(args) -> int:
    from ..budget import init_attitude_cov, load_param_cov, run_budget, second_moment
    from ..sensors import PARAM_BLOCKS, prior_covariance

    sc = scenario_from_args(args)
    if args.runs is not None:
        sc = sc.with_(runs=args.runs)
    after_cov, after_label = None, ""
    if args.calibration or args.init_attitude:
        try:
            prior = prior_covariance(sc.errors)
        except ValueError as exc:
            raise InputError(str(exc), source=sc.source, key="errors.draw",
                             fix="after-calibration rows need draw = 'normal'") from None
        after_cov = second_moment(sc.errors)
        labels = []
        if args.calibration:
            after_cov, _desc = load_param_cov(args.calibration, prior)
            labels.append("calibration")
        if args.init_attitude:
            s = PARAM_BLOCKS["init_att"]
            after_cov = after_cov.copy()
            after_cov[s, :] = 0.0
            after_cov[:, s] = 0.0
            after_cov[s, s] = init_attitude_cov(parse_triple(args.init_attitude, "--init-attitude"))
            labels.append("alignment")
        after_label = "after " + " and ".join(labels)

    from ..budget import budget_cases
    cases = budget_cases(sc, args.source, after_cov=after_cov)
    ctx = RunContext(args, lambda d: _plots().budget_figure_stems([(c.section, c.name) for c in cases], d),
                     n_cases=len(cases), duration=sc.duration)
    with ctx.runner() as runner:
        b = run_budget(sc, sources=args.source, after_cov=after_cov, after_label=after_label or "after",
                       runner=runner, runs_per_task=args.runs_per_task, output_step=args.output_step,
                       cache=ctx.cache, resume=args.resume, progress=ctx.progress)
        b.summary["scheduler"] = runner.description
    reused = sum(r.cached for r in b.rows)
    if reused:
        print(f"reused {reused} of {len(b.rows)} rows from {ctx.cache.folder}", file=sys.stderr)
    ctx.write(b, b.format_table(), lambda d: draw_figures(_plots().budget_figure_jobs(b, d),
                                                          1 if args.scheduler == "sync" else args.workers))
    return 0


__all__ = ["add_parser", "run", "add_common_run_options", "RunContext", "default_cache_dir", "parse_triple",
           "draw_figures"]
