"""The budget's orchestration, statistics, caching and outputs, on a stand-in engine with the
LinearEngine API (tests/fakes.py). The physics is tested in test_budget_physics.py."""
import json
import math

import numpy as np
import pytest

from rins_cal import budget as B
from rins_cal import units
from rins_cal.config import InputError
from rins_cal.parallel import TaskRunner
from rins_cal.scenario import load_scenario
from rins_cal.sensors import N_PARAMS, PARAM_BLOCKS, SOURCES, prior_covariance

from fakes import FakeEngine

FEW = ["gyro_bias", "gyro_random_walk", "initial_attitude", "all"]


@pytest.fixture(scope="module")
def sc():
    return load_scenario("jo2023").with_(duration=20 * units.HOUR)


def _budget(sc, **kw):
    kw.setdefault("sources", FEW)
    kw.setdefault("runs", 12)
    return B.run_budget(sc, factory=FakeEngine, runs_per_task=kw.pop("runs_per_task", 5), **kw)


def test_paper_weight_is_share_of_sum_of_trms():
    chk = B.paper_weight_check()
    # the paper's column is the share of the sum of TRMS, truncated to the printed digits
    assert chk["sum_of_trms"]["max_abs_diff_truncated"] == 0.0
    assert chk["sum_of_trms"]["max_abs_diff"] < 0.08
    assert chk["sum_of_trms_squared"]["max_abs_diff"] > 10.0


def test_weights_sum_to_100_and_mean_squares_add(sc):
    b = _budget(sc, sources=list(SOURCES) + ["all"])
    rows = [r for r in b.rows if r.name != "all"]
    assert math.isclose(sum(r.weight_pct for r in rows), 100.0, rel_tol=1e-12)
    assert math.isclose(sum(r.variance_pct for r in rows), 100.0, rel_tol=1e-12)
    # independent sources: the covariance mean squares add up exactly to the all-sources one
    assert math.isclose(sum(r.trms_cov ** 2 for r in rows), b.row("all").trms_cov ** 2, rel_tol=1e-9)
    assert b.row("gyro_bias").paper == 0.07 and b.row("all").paper is None


def test_same_numbers_whatever_the_scheduler_and_workers(sc):
    ref = _budget(sc)
    for sched, workers in (("local", 1), ("local", 2), ("fork", 2)):
        with TaskRunner(sched, workers) as tr:
            b = _budget(sc, runner=tr)
        for a, c in zip(ref.rows, b.rows):
            assert np.array_equal(a.run_trms, c.run_trms)
            assert a.trms_mc == c.trms_mc and a.trms_cov == c.trms_cov
            assert np.array_equal(a.curves.std_n, c.curves.std_n)
    # the task size changes only the round-off of the combined histories
    b = _budget(sc, runs_per_task=7)
    for a, c in zip(ref.rows, b.rows):
        assert np.array_equal(a.run_trms, c.run_trms)
        np.testing.assert_allclose(c.curves.std_e, a.curves.std_e, rtol=1e-10, atol=1e-9)
        np.testing.assert_allclose(c.curves.mean_n, a.curves.mean_n, rtol=1e-10, atol=1e-9)


def test_mc_curves_are_the_statistics_over_runs(sc):
    case = B.budget_cases(sc, ["initial_attitude"])[0]
    part = B._mc_task(case, 0, 12, sc.seed, 60.0, FakeEngine)
    res = FakeEngine(sc).monte_carlo(case.table, 12, sc.seed)
    np.testing.assert_allclose(part.mean_n, res.north.mean(axis=0), rtol=1e-12, atol=1e-9)
    b = _budget(sc, sources=["initial_attitude"])
    r = b.rows[0]
    np.testing.assert_allclose(r.curves.std_n, res.north.std(axis=0, ddof=1), rtol=1e-10, atol=1e-9)
    np.testing.assert_allclose(r.curves.rms_h, np.sqrt((res.north ** 2 + res.east ** 2).mean(axis=0)), rtol=1e-10)
    assert r.trms_mc == pytest.approx(math.sqrt(np.mean(res.trms ** 2)), rel=1e-12)


def test_mc_standard_error_matches_the_spread_of_repeated_monte_carlos():
    # 3000 independent "Monte Carlos" of 50 runs whose mean squares are chi-square(3)
    rng = np.random.default_rng(1)
    trms, se = [], []
    for _ in range(3000):
        q = (rng.standard_normal((50, 3)) ** 2).sum(axis=1)
        t, s = B._mc_stats(np.sqrt(q))
        trms.append(t)
        se.append(s)
    assert np.mean(se) == pytest.approx(np.std(trms), rel=0.06)
    assert np.mean(trms) == pytest.approx(math.sqrt(3.0), rel=0.01)


def test_cache_resume_and_interrupt(sc, tmp_path):
    cache = B.ResultCache(tmp_path / "cache")
    seen = []

    def interrupt(i, row):
        seen.append(row.name)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        _budget(sc, cache=cache, on_row=interrupt)
    assert len(list((tmp_path / "cache").glob("*.npz"))) == 2
    assert not list((tmp_path / "cache").glob(".*part*"))
    b = _budget(sc, cache=cache, resume=True)
    assert [r.cached for r in b.rows].count(True) == 2
    ref = _budget(sc)
    for a, c in zip(ref.rows, b.rows):
        assert np.array_equal(a.run_trms, c.run_trms) and a.trms_cov == c.trms_cov
        assert np.array_equal(a.curves.sigma_n, c.curves.sigma_n)
    # other inputs, other keys: nothing stale is reused
    b2 = _budget(sc, cache=cache, resume=True, runs=13)
    assert not any(r.cached for r in b2.rows)
    b3 = _budget(sc, cache=cache, resume=True, seed=7)
    assert not any(r.cached for r in b3.rows)
    # a damaged cache file is recomputed
    for p in (tmp_path / "cache").glob("*.npz"):
        p.write_bytes(b"garbage")
    b4 = _budget(sc, cache=cache, resume=True)
    assert not any(r.cached for r in b4.rows)
    # ... and written again in their place (an entry already there under its key is not rewritten)
    b5 = _budget(sc, cache=cache, resume=True)
    assert all(r.cached for r in b5.rows)


def test_json_and_csv(sc):
    b = _budget(sc)
    d = json.loads(b.to_json())
    assert d["format"] == "rins-cal budget"
    names = [r["name"] for r in d["rows"]]
    assert names == FEW
    for r in d["rows"]:
        for k in ("name", "trms_mc_nm", "trms_mc_stderr_nm", "trms_cov_nm", "paper_trms_nm", "weight_pct"):
            assert k in r
    r0 = d["rows"][0]
    assert r0["trms_mc_nm"] == pytest.approx(b.rows[0].trms_mc / 1852.0)
    assert r0["paper_trms_nm"] == 0.07
    lines = b.to_csv().splitlines()
    assert lines[0].startswith("section,name,label") and len(lines) == 1 + len(FEW)
    assert "Gyro constant bias" in b.format_table()


def test_second_moment_includes_fixed_errors():
    sc = load_scenario("jo2023")
    tab = sc.errors.only("gyro_bias")
    from dataclasses import replace
    fixed = replace(tab, fixed={"gyro_bias": np.array([1e-8, -2e-8, 3e-8])})
    m = B.second_moment(fixed)
    s = PARAM_BLOCKS["gyro_bias"]
    np.testing.assert_allclose(m[s, s], np.outer([1e-8, -2e-8, 3e-8], [1e-8, -2e-8, 3e-8]), rtol=1e-12)
    np.testing.assert_allclose(B.second_moment(tab), prior_covariance(tab))
    det = replace(tab, draw_mode="fixed")
    np.testing.assert_allclose(np.diag(B.second_moment(det))[s], [tab.gyro_bias ** 2] * 3)


def test_restrict_and_init_attitude_cov():
    p = np.arange(N_PARAMS * N_PARAMS, dtype=float).reshape(N_PARAMS, N_PARAMS)
    r = B.restrict_to(p, "accel_bias")
    s = PARAM_BLOCKS["accel_bias"]
    assert np.count_nonzero(r) == 9 and np.array_equal(r[s, s], p[s, s])
    assert np.array_equal(B.restrict_to(p, "all"), p)
    assert not B.restrict_to(p, "gyro_random_walk").any()
    c = B.init_attitude_cov([0.05, 0.05, 0.1])
    assert c[2, 2] == pytest.approx((0.1 * 2 * math.pi / 6400) ** 2)
    with pytest.raises(InputError):
        B.init_attitude_cov([0.1, -1, 0.1])


def test_load_param_cov_checks_the_matrix(tmp_path):
    prior = prior_covariance(load_scenario("jo2023").errors)
    good = tmp_path / "ok.json"
    good.write_text(json.dumps({"param_cov": (prior * 0.01).tolist()}))
    p, _ = B.load_param_cov(good, prior)
    np.testing.assert_allclose(p, prior * 0.01)
    for bad, msg in (({"param_cov": [[1.0, 2.0]]}, "shape"),
                     ({"param_cov": (np.triu(np.ones((45, 45)))).tolist()}, "symmetric"),
                     ({"param_cov": (-np.eye(45)).tolist()}, "positive semi-definite")):
        f = tmp_path / "bad.json"
        f.write_text(json.dumps(bad))
        with pytest.raises(InputError, match=msg):
            B.load_param_cov(f, prior)
    with pytest.raises(InputError, match="not found"):
        B.load_param_cov(tmp_path / "missing.json", prior)


def test_after_section_rows(sc):
    prior = B.second_moment(sc.errors)
    after = prior.copy()
    s = PARAM_BLOCKS["init_att"]
    after[s, s] = B.init_attitude_cov([0.01, 0.01, 0.02])
    cases = B.budget_cases(sc, None, after_cov=after)
    after_rows = [c for c in cases if c.section == "after"]
    # the whole budget again, each source with its own block of the covariance
    assert [c.name for c in after_rows] == list(SOURCES) + ["all"]
    assert all(c.param_cov is not None for c in after_rows)
    np.testing.assert_array_equal(after_rows[-1].param_cov, after)
    b = B.run_budget(sc, sources=["initial_attitude", "all"], runs=12, after_cov=after, factory=FakeEngine)
    ia, ia_after = b.row("initial_attitude"), b.row("initial_attitude", "after")
    # the fake is linear: sigmas 5x smaller give a covariance TRMS exactly 5x smaller
    assert ia_after.trms_cov == pytest.approx(ia.trms_cov / 5.0, rel=1e-9)
    assert abs(ia_after.z) < 3.5
    after = [r for r in b.rows if r.section == "after"]
    assert sum(r.weight_pct for r in after if r.name != "all") == pytest.approx(100.0)


def test_sweep_cases_and_values(sc):
    cases = B.sweep_cases(sc, ["thermal_gradient"], values=[0.01, 0.1])
    assert [c.table.thermal / units.DEG_PER_H_PER_G for c in cases] == pytest.approx([0.01, 0.1])
    cases = B.sweep_cases(sc, ["initial_attitude"], factors=[2.0])
    assert cases[0].table.init_heading == pytest.approx(2 * sc.errors.init_heading)
    with pytest.raises(InputError):
        B.sweep_cases(sc, ["nonsense"], values=[1.0])
    with pytest.raises(InputError):
        B.sweep_cases(sc, ["all"], values=[1.0])
    sw = B.run_sweep(sc, ["thermal_gradient"], values=[0.01, 0.1], runs=8, factory=FakeEngine)
    assert sw.points[1].row.trms_cov == pytest.approx(10 * sw.points[0].row.trms_cov, rel=1e-9)
    assert sw.points[0].paper == 0.29 and sw.points[1].paper == 2.9
    assert json.loads(sw.to_json())["points"][1]["value"] == pytest.approx(0.1)
