"""Every figure the commands write is checked as a reader would look at it: no text clipped
by the figure edge or running into another panel, no legend over data
(:func:`figure_checks.layout_problems` on the rendered figure, via matplotlib's text
extents and the data's display coordinates)."""
from pathlib import Path

import matplotlib
import pytest

matplotlib.use("Agg")
from matplotlib.figure import Figure  # noqa: E402

from figure_checks import layout_problems  # noqa: E402
from rins_cal.cli import main  # noqa: E402


@pytest.fixture
def checked(monkeypatch):
    """Record the layout problems of every figure saved while the test runs."""
    seen: dict[str, list[str]] = {}
    orig = Figure.savefig

    def savefig(self, fname, *a, **kw):
        name = getattr(fname, "name", str(fname))
        key = Path(str(name)).name.split(".part")[0].lstrip(".")
        key = key.rsplit(".", 1)[0] if "." in key else key
        if key not in seen:
            seen[key] = layout_problems(self)
        return orig(self, fname, *a, **kw)

    monkeypatch.setattr(Figure, "savefig", savefig)
    return seen


def _clean(seen):
    bad = {k: v for k, v in seen.items() if v}
    assert seen, "no figure was written"
    assert not bad, "\n".join(f"{k}: {'; '.join(v)}" for k, v in sorted(bad.items()))


def test_budget_figures_are_readable(tmp_path, checked, monkeypatch):
    """One source (the accelerometer scale factor, whose fast oscillation is the hard case)
    before and after alignment: the bars of both sections, the row figures and fig5."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    # 4 h at a 40 s step: enough samples for the fast oscillation (the turns) to need its envelope
    rc = main(["budget", "--hours", "4", "--output-step", "40", "--runs", "2", "--scheduler", "sync", "--no-cache",
               "--quiet", "--source", "accel_scale_factor", "--init-attitude", "0.02,0.02,0.08",
               "--plot", str(tmp_path / "figs")])
    assert rc == 0
    for stem in ("budget-bars", "budget-bars-after", "error-scenario-accel_scale_factor", "fig5-accel"):
        assert stem in checked
    _clean(checked)


@pytest.mark.slow
def test_every_budget_figure_is_readable(tmp_path, checked, monkeypatch):
    """The default budget's figures (every row, both sections, fig4 and fig5) at 100 h."""
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    # sync: the figures drawn in this process, where the checking savefig is patched (not in forked workers)
    rc = main(["budget", "--runs", "4", "--no-cache", "--quiet", "--scheduler", "sync",
               "--init-attitude", "0.02,0.02,0.08", "--plot", str(tmp_path / "figs")])
    assert rc == 0
    for stem in ("budget-bars", "budget-bars-after", "error-scenario-all", "fig4-gyro", "fig5-accel"):
        assert stem in checked
    _clean(checked)


def test_sweep_figures_are_readable(tmp_path, checked):
    for i, extra in enumerate((["--source", "thermal_gradient", "--values", "0.01,0.1"],
                               ["--schemes", "none,jo2023-16", "--source", "gyro_bias", "accel_scale_factor"])):
        rc = main(["sweep", "--hours", "2", "--output-step", "120", "--runs", "2", "--scheduler", "sync", "--no-cache",
                   "--quiet",
                   "--plot", str(tmp_path / f"s{i}")] + extra)
        assert rc == 0
    _clean(checked)


def test_checker_finds_a_covering_legend_and_clipped_text():
    """The checks can fail: a legend over the data and a title wider than the figure."""
    fig = Figure(figsize=(3, 2))
    ax = fig.subplots()
    ax.plot([0, 1], [0, 1], label="a line under its legend")
    ax.legend(loc="center")
    ax.set_title("a title far too long to fit into a figure three inches wide, so it is clipped")
    problems = layout_problems(fig)
    assert any("legend" in p for p in problems) and any("clipped" in p for p in problems)


def test_navigate_figure_is_readable(tmp_path, checked):
    data = tmp_path / "d.npz"
    assert main(["simulate", "--hours", "0.2", "--rate", "10", "-o", str(data)]) == 0
    assert main(["navigate", str(data), "--plot", str(tmp_path / "err.png")]) == 0
    assert "err" in checked
    _clean(checked)
