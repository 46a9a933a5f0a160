"""Issue 9 on the realistic instrument: the Cramer-Rao bound with the processes, turns of any
rate profile, time stamps with jitter and dropped samples, the automatic bias model, the
encoder in the segmentation."""
import math
from dataclasses import replace

import numpy as np
import pytest

from rins_cal import units
from rins_cal.config import InputError
from rins_cal.fit import FitOptions, fit
from rins_cal.fit.crb_process import Processes, _gm_point_interval, _rw_interval_cov, gm_interval_cov, \
    process_cramer_rao
from rins_cal.fit.estimate import fit_stats
from rins_cal.fit.realistic_doc import short_procedure
from rins_cal.fit.segment import detect_turns
from rins_cal.fit.stats import reduce_dataset
from rins_cal.fit.validate import (REALISTIC, WOBBLE, realistic_dataset, realistic_options, realistic_scenario,
                                   validation_scenario)
from rins_cal.instrument import Instrument
from rins_cal.procedure import simulate_procedure
from rins_cal.timing import Timing
from rins_cal.turntable import Turntable
from rins_cal.sensors import to_vector


def _quad(f, a, b, n=600):
    x = np.linspace(a, b, n + 1)
    xm = 0.5 * (x[1:] + x[:-1])
    return xm, np.diff(x)


def test_process_covariance_closed_forms_against_quadrature():
    lo, hi, tau = np.array([0.0, 100.0, 400.0]), np.array([100.0, 400.0, 500.0]), 250.0
    gm, rw = gm_interval_cov(lo, hi, tau), _rw_interval_cov(lo, hi)
    pts = np.array([0.0, 100.0, 400.0, 500.0])
    gp = _gm_point_interval(pts, lo, hi, tau)
    for i in range(3):
        ti, wi = _quad(None, lo[i], hi[i])
        for j in range(3):
            tj, wj = _quad(None, lo[j], hi[j])
            k = np.exp(-np.abs(ti[:, None] - tj[None, :]) / tau)
            assert gm[i, j] == pytest.approx(wi @ k @ wj, rel=1e-4)
            assert rw[i, j] == pytest.approx(wi @ np.minimum(ti[:, None], tj[None, :]) @ wj, rel=1e-4)
        for p, t in enumerate(pts):
            assert gp[p, i] == pytest.approx(np.exp(-np.abs(t - ti) / tau) @ wi, rel=1e-4)


@pytest.fixture(scope="module")
def short():
    return short_procedure()


def _efficiency(short, rate, ramps):
    sc = realistic_scenario(rate, ramps=ramps, timing=True)
    opts = realistic_options(True)
    d, e = realistic_dataset(sc, short, 2, wobble=True)
    res = fit(d, short.estimate, prior=sc.errors, options=opts)
    crb = process_cramer_rao(sc, short, e, short.estimate, prior=sc.errors, options=opts,
                             processes=Processes.of(e, WOBBLE))
    white = process_cramer_rao(sc, short, e, short.estimate, prior=sc.errors, options=opts,
                               processes=Processes(e.gyro_arw, e.accel_vrw))
    return res, crb, white


def test_sigmas_within_20_percent_of_the_process_bound(short):
    """Gauss-Markov instabilities, quantum, accelerometer noise, base wobble, time stamps (1 Hz,
    constant-rate turns; the ramped case at 10 Hz is the slow test below)."""
    res, crb, white = _efficiency(short, 1.0, False)
    ratio = res.sigma / crb.sigma
    assert np.all((ratio > 0.8) & (ratio < 1.2)), dict(zip(res.names, np.round(ratio, 3)))
    # the white-noise bound is no bound here: the processes dominate the accelerometer biases
    assert np.min(res.sigma / white.sigma) > 1.3
    assert np.max(res.sigma / white.sigma) > 4.0


@pytest.mark.slow
def test_sigmas_within_20_percent_of_the_process_bound_with_ramped_turns(short):
    res, crb, _ = _efficiency(short, 10.0, True)
    ratio = res.sigma / crb.sigma
    assert np.all((ratio > 0.8) & (ratio < 1.2)), dict(zip(res.names, np.round(ratio, 3)))


@pytest.mark.parametrize("jerk", [0.0, math.radians(12.0)], ids=["trapezoidal", "jerk-limited"])
def test_turns_of_any_rate_profile(short, jerk):
    sc = realistic_scenario(10.0, ramps=True, timing=False, jerk=jerk)
    e = sc.errors.draw(sc.seed, 4)
    d = simulate_procedure(sc, short, e, run=4)
    res = fit(d, "default", prior=sc.errors)
    g = res.consistency["groups"]
    for k in ("gyro_turns", "accel_turns", "gyro_stops", "accel_stops"):
        assert g[k]["ok"], (k, g[k])
    assert all(abs(t["z"]) < 5 for t in res.consistency["turns"])
    assert all(abs(t["angle"]) in (pytest.approx(math.pi), pytest.approx(math.pi / 2)) for t in res.consistency["turns"])
    a = np.linalg.pinv(res.E) @ to_vector(e)
    z = (res.estimate - a) / res.sigma
    assert np.max(np.abs(z)) < 4.5
    # the same data read as constant-rate turns (the segment table's rate and duration): far off
    st = reduce_dataset(d)
    assert len(st.path) > len(st.segments) + 2 * short.n_turns        # the ramps are followed
    st.path = None
    bad = fit_stats(st, "default", prior=sc.errors)
    assert bad.residuals["gyro_turns"]["chi2"] > 100 * res.residuals["gyro_turns"]["chi2"]
    assert bad.warnings


def test_jitter_and_dropped_samples(short, tmp_path, capsys):
    sc = validation_scenario(2.0)
    sc = sc.with_(instrument=Instrument(timing=Timing(jitter=0.3 / 2.0, drop_rate=2e-3)))
    e = sc.errors.draw(sc.seed, 5)
    d = simulate_procedure(sc, short, e, run=5)
    n_drop = d.meta["timing"]["n_dropped"]
    assert n_drop > 10
    res = fit(d, "default", prior=sc.errors)
    assert res.timing["dropped"] == n_drop
    # the command line reports the clock, the bias model, and stores both
    from rins_cal.cli import main
    from rins_cal.dataset import write_dataset
    path = write_dataset(tmp_path / "jitter.npz", d)
    assert main(["fit", str(path), "-o", str(tmp_path / "c.json")]) == 0
    out = capsys.readouterr().out
    assert f"{n_drop} dropped" in out and "bias model (auto): constant biases" in out
    import json
    doc = json.loads((tmp_path / "c.json").read_text())
    assert doc["timing"]["dropped"] == n_drop and doc["bias_model"]["mode"] == "auto"
    assert all(v["ok"] for v in res.consistency["groups"].values())
    a = np.linalg.pinv(res.E) @ to_vector(e)
    assert np.max(np.abs((res.estimate - a) / res.sigma)) < 4.5
    # without the time stamps the dropped samples shift everything after them: refused or far off
    blind = replace(d, t_stamp=None)
    try:
        r2 = fit(blind, "default", prior=sc.errors)
    except InputError:                  # refused (turns and stops shifted against the segment table)
        pass
    else:
        assert r2.residuals["total"]["chi2"] > 10 * res.residuals["total"]["chi2"]


def test_auto_bias_model_picks_constant_and_gauss_markov(short):
    sc = validation_scenario(0.5)
    e0 = sc.errors.draw(sc.seed, 1)
    const = fit(simulate_procedure(sc, short, e0, run=1), "default", prior=sc.errors)
    assert const.bias_model["mode"] == "auto"
    assert const.bias_model["gyro"] is None and const.bias_model["accel"] is None
    truth = {**REALISTIC, "gyro_bi_sigma": 0.005 * units.DEG_PER_H}
    gm = fit(simulate_procedure(sc, short, replace(e0, **truth), run=1), "default", prior=sc.errors)
    for sensor, key in (("gyro", "gyro_bi_sigma"), ("accel", "accel_bi_sigma")):
        ch = gm.bias_model[sensor]
        assert ch is not None, gm.bias_model["table"]
        assert 0.4 < ch["sigma"] / truth[key] < 2.5
    assert any("Gauss-Markov states" in s for s in gm.states)
    assert any("bias model (auto): gyro: Gauss-Markov" in s for s in gm.selection)
    # forced constant biases: no states, whatever the data
    forced = fit(simulate_procedure(sc, short, replace(e0, **truth), run=1), "default", prior=sc.errors,
                 options=FitOptions(bias_model="constant"))
    assert not any("Gauss-Markov states" in s for s in forced.states)


def test_encoder_finds_the_turns_the_gyro_does_not_show(short):
    sc = validation_scenario(2.0).with_(instrument=Instrument(turntable=Turntable(
        accel=math.radians(6.0), encoder=True, encoder_resolution=0.36 * units.ARCSEC,
        encoder_noise=0.2 * units.ARCSEC)))
    d = simulate_procedure(sc, short, run=0)
    assert d.encoder is not None
    found = detect_turns(d.dtheta, d.dt, t_end=d.time, encoder=d.encoder)
    assert len(found) == short.n_turns
    # a gyro channel that misses a turn (its samples replaced by a stop's): the encoder still sees it
    seg = d.meta["segments"]
    k = int(np.flatnonzero(np.asarray(seg["kind"]) == 1)[2])
    t0, t1 = seg["t0"][k], seg["t0"][k] + seg["duration"][k]
    i0, i1 = int(t0 / d.dt) - 2, int(t1 / d.dt) + 2
    dth = d.dtheta.copy()
    dth[i0:i1] = d.dtheta[i0 - (i1 - i0) - 10:i0 - 10]
    assert len(detect_turns(dth, d.dt, t_end=d.time)) == short.n_turns - 1
    assert len(detect_turns(dth, d.dt, t_end=d.time, encoder=d.encoder)) == short.n_turns
    # and the fit follows the encoder's path through the ramps
    res = fit(d, "default", prior=sc.errors)
    assert res.consistency["groups"]["accel_turns"]["ok"] and res.consistency["groups"]["gyro_turns"]["ok"]
