"""Figures of the error budget (PNG and SVG, matplotlib's Agg backend, no global state).

* :func:`source_figure` — one source: north and east position error versus time, the
  Monte Carlo mean with its +-1 sigma band (spread over runs) and the covariance
  +-sigma overlaid, and the horizontal RMS error of both methods (the paper's
  Figures 4 and 5 show these per source);
* :func:`group_figure` — several sources side by side (paper Figure 4: gyro errors,
  thermal gradient and geomagnetic; Figure 5: accelerometer errors and initial attitude);
* :func:`budget_bars` — the budget as bars: covariance, Monte Carlo with its standard
  error, and the paper's Table 5 value;
* :func:`sweep_figure` — TRMS against the swept magnitude or scheme (Figures 6 and 7
  are the paper's thermal-gradient and geomagnetic sweeps).

Every figure is written as ``STEM.png`` and ``STEM.svg`` through a temporary file.
"""
from __future__ import annotations

from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use("Agg")
from matplotlib.backends.backend_agg import FigureCanvasAgg  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402
import numpy as np  # noqa: E402

from . import units  # noqa: E402
from .outputs import atomic_write  # noqa: E402

__all__ = ["FORMATS", "figure_paths", "source_figure", "group_figure", "budget_bars", "sweep_figure",
           "budget_figure_stems", "write_budget_figures", "budget_figure_jobs", "PAPER_FIGURE_GROUPS"]

FORMATS = ("png", "svg")
#: the paper's Figures 4 and 5: which sources each shows
PAPER_FIGURE_GROUPS = {
    "fig4-gyro": ("Gyro errors, temperature gradient and geomagnetic field (cf. Jo & Park 2023, Fig. 4)",
                  ("gyro_bias", "gyro_scale_factor", "gyro_misalignment", "gyro_random_walk", "thermal_gradient",
                   "geomagnetic")),
    "fig5-accel": ("Accelerometer errors and initial attitude (cf. Jo & Park 2023, Fig. 5)",
                   ("accel_bias", "accel_scale_factor", "accel_misalignment", "initial_attitude")),
}


def figure_paths(stem: str | Path) -> list[Path]:
    stem = Path(stem)
    return [stem.with_name(f"{stem.name}.{ext}") for ext in FORMATS]


def _save(fig: Figure, stem: str | Path) -> list[Path]:
    FigureCanvasAgg(fig)
    out = []
    for path, ext in zip(figure_paths(stem), FORMATS):
        meta = {"Date": None} if ext == "svg" else {"Software": None}
        # a fixed hash salt makes the SVG element ids, hence the files, reproducible
        with matplotlib.rc_context({"svg.hashsalt": "rins-cal"}):
            atomic_write(path, lambda fh: fig.savefig(fh, format=ext, dpi=110, metadata=meta))
        out.append(path)
    return out


def _hours(t):
    return np.asarray(t) / units.HOUR


MAX_POINTS = 1500
#: bins of the envelope drawn where a curve oscillates faster than the figure can show
ENVELOPE_BINS = 300


def _thin(curves):
    """The curves at most every MAX_POINTS-th output time (keeps the SVG files small; the
    histories are smooth on that scale: 100 h at 60 s is thinned to 4 min)."""
    from dataclasses import fields, replace
    k = max(1, int(np.ceil(len(curves.t) / MAX_POINTS)))
    if k == 1:
        return curves
    idx = np.unique(np.append(np.arange(0, len(curves.t), k), len(curves.t) - 1))
    return replace(curves, **{f.name: np.asarray(getattr(curves, f.name))[idx] for f in fields(curves)})


def _oscillates(y) -> bool:
    """True when a curve changes direction in more than one output step in ten: a line
    through its samples would fill a block (the turns of the scheme, sampled every 60 s)."""
    d = np.diff(np.asarray(y, dtype=float))
    if d.size < 200:
        return False
    return np.count_nonzero(np.diff(np.sign(d)) != 0) > 0.1 * d.size


def _n_bins(n: int, hours: float | None = None) -> int:
    """Bins of the envelope: at least ten samples each, and an hour wide at most (wider than
    a rotation cycle, so the bin means do not beat with it), between 20 and ENVELOPE_BINS."""
    nb = max(20, n // 10)
    if hours:
        nb = max(nb, int(np.ceil(hours)))
        nb = min(nb, max(20, int(np.ceil(hours))))
    return int(min(ENVELOPE_BINS, nb))


def _envelope(th, y):
    """Per-bin minimum, maximum and mean of ``y`` (:func:`_n_bins` bins of time)."""
    y = np.asarray(y, dtype=float)
    hours = float(th[-1] - th[0]) if len(th) > 1 else None
    edges = np.linspace(0, len(y), _n_bins(len(y), hours) + 1).astype(int)
    sl = [slice(a, b) for a, b in zip(edges[:-1], edges[1:]) if b > a]
    tc = np.array([np.mean(th[s]) for s in sl])
    return tc, np.array([y[s].min() for s in sl]), np.array([y[s].max() for s in sl]), \
        np.array([y[s].mean() for s in sl])


def _curve(ax, th, y, *, color, ls="-", lw=1.0, label=None, band=True):
    """A history as a line, or, where it oscillates faster than the figure resolves, as
    the band between its per-bin extremes with the per-bin mean as the line."""
    th, y = np.asarray(th), np.asarray(y)
    if band and _oscillates(y):
        tc, lo, hi, mean = _envelope(th, y)
        ax.fill_between(tc, lo, hi, color=color, alpha=0.18, lw=0)
        ax.plot(tc, mean, color=color, ls=ls, lw=lw, label=label)
        return True
    k = max(1, int(np.ceil(len(th) / MAX_POINTS)))  # thinned as _thin does
    idx = np.unique(np.append(np.arange(0, len(th), k), len(th) - 1)) if len(th) else slice(None)
    ax.plot(th[idx], y[idx], color=color, ls=ls, lw=lw, label=label)
    return False


_ENVELOPE_NOTE = "shaded: range of a fast oscillation (the turns), line: its mean over {} min"


def _source_axes(axs, row):
    """North, east and horizontal panels of one row; returns True where an envelope was drawn."""
    full = row.curves
    c = _thin(full)
    th, th_full = _hours(c.t), _hours(full.t)
    nm = units.NM
    env = False
    for ax, mean, std, sig, comp, fm, fs in ((axs[0], c.mean_n, c.std_n, c.sigma_n, "north", full.mean_n, full.sigma_n),
                                             (axs[1], c.mean_e, c.std_e, c.sigma_e, "east", full.mean_e, full.sigma_e)):
        if _oscillates(fm) or _oscillates(fs):
            env |= _curve(ax, th_full, fm / nm, color="C0", label="Monte Carlo mean")
            env |= _curve(ax, th_full, fs / nm, color="C3", ls="--", label="covariance $\\pm\\sigma$")
            _curve(ax, th_full, -fs / nm, color="C3", ls="--")
        else:
            ax.fill_between(th, (mean - std) / nm, (mean + std) / nm, color="C0", alpha=0.25, lw=0,
                            label="Monte Carlo mean $\\pm 1\\sigma$ over runs")
            ax.plot(th, mean / nm, color="C0", lw=1.0, label="Monte Carlo mean")
            ax.plot(th, sig / nm, color="C3", lw=1.0, ls="--", label="covariance $\\pm\\sigma$")
            ax.plot(th, -sig / nm, color="C3", lw=1.0, ls="--")
        ax.set_ylabel(f"{comp} error [NM]")
        ax.grid(alpha=0.3)
    ax = axs[2]
    env |= _curve(ax, th_full, full.rms_h / nm, color="C0", lw=1.2, label=f"Monte Carlo RMS ({row.runs} runs)")
    env |= _curve(ax, th_full, full.sigma_h / nm, color="C3", ls="--", label="covariance $\\sigma_h$")
    ax.set_ylabel("horizontal RMS [NM]")
    ax.set_xlabel("time [h]")
    ax.grid(alpha=0.3)
    return env


def _wrap(text: str, fig, fontsize: float = 10.0) -> str:
    """``text`` broken into lines that fit the figure's width (about 0.55 em a character)."""
    import textwrap
    width = max(20, int(fig.get_figwidth() * 72 / (0.55 * fontsize)))
    return "\n".join(textwrap.fill(line, width) for line in text.split("\n"))


def _bin_minutes(t) -> float:
    if len(t) < 2:
        return 0.0
    span = float(t[-1] - t[0])
    return span / _n_bins(len(t), span / units.HOUR) / units.MINUTE


def _legend_below(fig, axs, ncol=3, note: str = ""):
    """One legend for the figure, outside the axes (below them): it never covers data."""
    handles, labels = [], []
    for ax in np.ravel(axs):
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels and not lab.startswith("_"):
                handles.append(h)
                labels.append(lab)
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncol=ncol, fontsize=8, frameon=False,
                   title=note or None, title_fontsize=7)


def source_figure(row, stem: str | Path, *, subtitle: str = "") -> list[Path]:
    """Figure of one budget row (see the module docstring)."""
    fig = Figure(figsize=(8.0, 8.0), layout="constrained")
    axs = fig.subplots(3, 1, sharex=True)
    env = _source_axes(axs, row)
    nm = units.NM
    what = f"{row.label} ({row.magnitude})" if row.magnitude else row.label
    fig.suptitle(_wrap(f"{what}\nTRMS Monte Carlo {row.trms_mc / nm:.3g} $\\pm$ "
                       f"{row.trms_mc_stderr / nm:.2g} NM, covariance {row.trms_cov / nm:.3g} NM"
                       + (f"\n{subtitle}" if subtitle else ""), fig), fontsize=10)
    _legend_below(fig, axs, ncol=3, note=_ENVELOPE_NOTE.format(f"{_bin_minutes(row.curves.t):.0f}") if env else "")
    return _save(fig, stem)


def group_figure(rows: Sequence, title: str, stem: str | Path) -> list[Path]:
    """Horizontal RMS error versus time of several rows, one panel each: Monte Carlo RMS
    over runs and the covariance sigma, with each row's TRMS by both."""
    n = len(rows)
    cols = 2 if n > 1 else 1
    nr = (n + cols - 1) // cols
    fig = Figure(figsize=(5.4 * cols, 2.7 * nr + 1.2), layout="constrained")
    axs = np.atleast_1d(fig.subplots(nr, cols, squeeze=False).ravel())
    nm = units.NM
    env = False
    for ax, row in zip(axs, rows):
        c = row.curves
        th = _hours(c.t)
        env |= _curve(ax, th, c.rms_h / nm, color="C0", lw=1.1, label="Monte Carlo RMS over runs")
        env |= _curve(ax, th, c.sigma_h / nm, color="C3", ls="--", label="covariance $\\sigma_h$")
        ax.set_title(f"{row.label}\nTRMS {row.trms_mc / nm:.3g} NM (MC), {row.trms_cov / nm:.3g} NM (cov)",
                     fontsize=8.5)
        ax.set_ylabel("horizontal error [NM]", fontsize=8)
        ax.tick_params(labelsize=8)
        ax.grid(alpha=0.3)
    for ax in axs[n:]:
        ax.set_visible(False)
    for ax in axs[max(0, n - cols):n]:
        ax.set_xlabel("time [h]", fontsize=8)
    runs = rows[0].runs if rows else 0
    fig.suptitle(_wrap(f"{title}\nhorizontal position error: RMS over {runs} Monte Carlo runs and covariance",
                       fig), fontsize=10)
    _legend_below(fig, axs[:n], ncol=2,
                  note=_ENVELOPE_NOTE.format(f"{_bin_minutes(rows[0].curves.t):.0f}") if env else "")
    return _save(fig, stem)


def budget_bars(budget, stem: str | Path, section: str = "scenario") -> list[Path]:
    """Bar chart of a budget section: ours (covariance, MC +- standard error) and, where
    the paper ran the same setup, the paper's Table 5 value."""
    rows = [r for r in budget.rows if r.section == section]
    nm = units.NM
    y = np.arange(len(rows))
    paper = np.array([np.nan if r.paper is None else r.paper for r in rows])
    with_paper = bool(np.isfinite(paper).any())
    height = (0.42 if with_paper else 0.32) * len(rows) + 2.0
    fig = Figure(figsize=(9.0, height), layout="constrained")
    ax = fig.subplots()
    cov = np.array([r.trms_cov / nm for r in rows])
    mc = np.array([r.trms_mc / nm for r in rows])
    se = np.array([r.trms_mc_stderr / nm for r in rows])
    nb = 3 if with_paper else 2
    h = 0.8 / nb
    ax.barh(y - (nb - 1) * h / 2, cov, h, color="C3", label="ours, covariance")
    ax.barh(y - (nb - 1) * h / 2 + h, mc, h, xerr=np.nan_to_num(se), color="C0",
            label="ours, Monte Carlo $\\pm$ standard error", error_kw={"lw": 0.8})
    if with_paper:
        ax.barh(y + h, np.nan_to_num(paper), h, color="0.6", label="Jo & Park 2023, Table 5")
    ax.set_yticks(y, [r.label for r in rows], fontsize=8)
    ax.invert_yaxis()
    ax.set_xscale("log")
    finite = np.concatenate([cov[cov > 0], mc[mc > 0], paper[np.isfinite(paper) & (paper > 0)]])
    if finite.size:
        ax.set_xlim(finite.min() / 3.0, finite.max() * 3.0)
    ax.set_xlabel("TRMS horizontal position error [NM] (log scale)")
    ax.grid(axis="x", alpha=0.3, which="both")
    s = budget.summary
    zero = [r.label for r, a, b in zip(rows, cov, mc) if not (a > 0 and b > 0)]
    note = ("no bar (zero on the log axis): " + ", ".join(zero)) if zero else ""
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=nb, fontsize=8, frameon=False,
               title=note or None, title_fontsize=7)
    what = "" if section == "scenario" else f"\n{s.get('after', section)}"
    fig.suptitle(_wrap(f"{s['hours']:g} h error budget, scheme {s['scheme']}, {s['latitude_deg']:.4g} deg N, "
                       f"{s['runs']} Monte Carlo runs{what}", fig), fontsize=10)
    return _save(fig, stem)


def sweep_figure(sweep, stem: str | Path) -> list[Path]:
    """TRMS against the swept value (one line per source and scheme) or per scheme (bars)."""
    nm = units.NM
    pts = sweep.points
    by_value = any(p.value is not None for p in pts)
    fig = Figure(figsize=(8.0, 5.2 if by_value else 6.0), layout="constrained")
    ax = fig.subplots()
    note = ""
    if by_value:
        groups: dict = {}
        for p in pts:
            groups.setdefault((p.source, p.scheme), []).append(p)
        for (src, sch), g in groups.items():
            v = np.array([p.value for p in g])
            ax.errorbar(v, [p.row.trms_mc / nm for p in g], yerr=[p.row.trms_mc_stderr / nm for p in g], fmt="o",
                        ms=4, capsize=3, label=f"{src}, {sch}: Monte Carlo $\\pm$ s.e.")
            ax.plot(v, [p.row.trms_cov / nm for p in g], "-", lw=1.0, label=f"{src}, {sch}: covariance")
            pv = [(p.value, p.paper) for p in g if p.paper is not None]
            if pv:
                ax.plot(*zip(*pv), "s", color="0.4", ms=6, mfc="none", label="Jo & Park 2023")
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"magnitude [{pts[0].unit}]")
        title = f"TRMS over the magnitude of {', '.join(dict.fromkeys(p.source for p in pts))}"
    else:
        schemes = list(dict.fromkeys(p.scheme for p in pts))
        sources = list(dict.fromkeys(p.source for p in pts))
        w = 0.8 / max(1, len(schemes))
        x = np.arange(len(sources))
        zero = []
        for k, sch in enumerate(schemes):
            vals = np.array([next((p.row.trms / nm for p in pts if p.scheme == sch and p.source == s), np.nan)
                             for s in sources])
            xs = x + (k - (len(schemes) - 1) / 2) * w
            ax.bar(xs, vals, w, label=sch)
            for xi, v, s in zip(xs, vals, sources):
                if not v > 0:
                    zero.append(f"{s} ({sch})")
                    ax.annotate("0", (xi, 0), xycoords=("data", "axes fraction"), xytext=(0, 2),
                                textcoords="offset points", ha="center", va="bottom", fontsize=6)
        ax.set_xticks(x, sources, rotation=35, ha="right", fontsize=8)
        ax.set_yscale("log")
        title = "TRMS of each source by rotation scheme"
        if zero:
            note = "'0': zero TRMS, no bar on the log axis"
    s = getattr(sweep, "summary", {}) or {}
    if "hours" in s:
        title += f" ({s['hours']:g} h, {s.get('runs', '?')} Monte Carlo runs)"
    ax.set_title(_wrap(title, fig), fontsize=10)
    ax.set_ylabel("TRMS horizontal position error [NM]")
    ax.grid(alpha=0.3, which="both")
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center",
               ncol=2 if by_value else min(5, len(ax.get_legend_handles_labels()[0]) or 1),
               fontsize=7, frameon=False, title=note or None, title_fontsize=7)
    return _save(fig, stem)


def budget_figure_stems(budget_rows_or_names, folder: str | Path) -> list[Path]:
    """The figure stems :func:`write_budget_figures` writes for rows named ``(section, name)``."""
    folder = Path(folder)
    stems = [folder / "budget-bars"]
    sections = []
    for sec, name in budget_rows_or_names:
        stems.append(folder / f"error-{sec}-{name}")
        if sec not in sections:
            sections.append(sec)
    stems += [folder / f"budget-bars-{sec}" for sec in sections if sec != "scenario"]
    names = {n for s, n in budget_rows_or_names if s == "scenario"}
    stems += [folder / k for k, (_, src) in PAPER_FIGURE_GROUPS.items() if names & set(src)]
    return stems


def budget_figure_jobs(budget, folder: str | Path) -> list[tuple]:
    """The figures of a budget as independent jobs ``(function, args, kwargs)``, each
    returning the files it wrote (so they can be drawn in parallel)."""
    folder = Path(folder)
    jobs = [(budget_bars, (budget, folder / "budget-bars"), {})]
    for sec in dict.fromkeys(r.section for r in budget.rows):
        if sec != "scenario":
            jobs.append((budget_bars, (budget, folder / f"budget-bars-{sec}"), {"section": sec}))
    for r in budget.rows:
        jobs.append((source_figure, (r, folder / f"error-{r.section}-{r.name}"),
                     {"subtitle": f"scheme {budget.summary['scheme']}, {budget.summary['hours']:g} h"}))
    for key, (title, src) in PAPER_FIGURE_GROUPS.items():
        rows = [r for r in budget.rows if r.section == "scenario" and r.name in src]
        if rows:
            jobs.append((group_figure, (rows, title, folder / key), {}))
    return jobs


def write_budget_figures(budget, folder: str | Path) -> list[Path]:
    """All figures of a budget into ``folder``; returns the files written."""
    return [p for fn, args, kw in budget_figure_jobs(budget, folder) for p in fn(*args, **kw)]
