"""The README's main job: ``rins-cal run`` on the shipped defaults."""
import json
import subprocess
import sys
from pathlib import Path

from rins_cal.cli import budget as budget_cli
from rins_cal.cli import main
from rins_cal.plots import budget_figure_stems, figure_paths


def test_run_pipeline_end_to_end_and_refuses_to_overwrite(tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    argv = ["run", "--out", str(out), "--runs", "8"]
    # The run asks for every figure of its budget (checked below); one figure of each kind
    # (bars, a row, a paper figure) is drawn from the run's own rows, through the same
    # forked drawing. Drawing all 26 (52 files, ~70% of this test) adds nothing the kinds do
    # not show: the layout of each kind is checked in test_figures.py, every default figure
    # by the slow test_every_budget_figure_is_readable.
    asked, drawn = [], []
    draw = budget_cli.draw_figures

    def draw_one_of_each_kind(jobs, workers=None):
        asked.extend(jobs)
        kinds = {}
        for job in jobs:
            kinds.setdefault(job[0].__name__, job)
        drawn.extend(kinds.values())
        return draw(list(kinds.values()), workers)

    monkeypatch.setattr(budget_cli, "draw_figures", draw_one_of_each_kind)
    assert main(argv) == 0
    stdout = capsys.readouterr().out
    for name in ("calibration.json", "aligned-state.json", "budget.json", "budget.csv"):
        assert (out / name).is_file(), name
    rows = json.loads((out / "budget.json").read_text())["rows"]
    figures = out / "figures"
    assert {Path(job[1][-1]) for job in asked} == set(budget_figure_stems([(r["section"], r["name"]) for r in rows],
                                                                          figures))
    assert sorted(job[0].__name__ for job in drawn) == ["budget_bars", "group_figure", "source_figure"]
    for job in drawn:
        for f in figure_paths(job[1][-1]):
            assert f.is_file() and f.stat().st_size > 0, f
    assert any(figures.glob("*.png"))
    cov = {(r["section"], r["name"]): r["trms_cov_nm"] for r in rows}
    # what calibration buys (issue 4) and what alignment buys (issue 5), on the shipped data
    for src in ("thermal_gradient", "geomagnetic"):
        assert cov[("after", src)] < cov[("scenario", src)] / 10, src
    assert cov[("after", "initial_attitude")] < cov[("scenario", "initial_attitude")]
    assert cov[("after", "gyro_random_walk")] == cov[("scenario", "gyro_random_walk")]
    assert "after calibration and alignment" in stdout
    # the command as a user types it: refuses to overwrite, exit status 2, no traceback
    before = (out / "budget.json").read_bytes()
    r2 = subprocess.run([sys.executable, "-m", "rins_cal.cli"] + argv, capture_output=True, text=True)
    assert r2.returncode == 2 and "exists" in r2.stderr and "Traceback" not in r2.stderr
    assert (out / "budget.json").read_bytes() == before
