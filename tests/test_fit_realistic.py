"""The fit on realistic data (post-processed simulator output, tests/realistic_data.py):
noise apart from quantisation, the consistency report and --strict, sanity refusals."""
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
from realistic_data import Realism, make_realistic, quantise  # noqa: E402

from rins_cal import units  # noqa: E402
from rins_cal.cli import main  # noqa: E402
from rins_cal.config import InputError  # noqa: E402
from rins_cal.dataset import write_dataset  # noqa: E402
from rins_cal.fit import FitOptions, fit  # noqa: E402
from rins_cal.fit.sanity import check_data  # noqa: E402
from rins_cal.fit.stats import noise_from_block_lengths  # noqa: E402
from rins_cal.fit.validate import validation_scenario  # noqa: E402
from rins_cal.procedure import load_procedure, simulate_procedure  # noqa: E402


@pytest.fixture(scope="module")
def sc():
    return validation_scenario(0.5)


@pytest.fixture(scope="module")
def ideal(sc):
    return simulate_procedure(sc, load_procedure("dwell-zyy-coil"), run=3)


@pytest.mark.parametrize("rate", [100.0, 0.5])
def test_noise_estimate_separates_quantisation_from_white_noise(rate):
    rng = np.random.default_rng(5)
    dt = 1.0 / rate
    n = int(4 * 3600 * rate)
    s = 0.001 * units.DEG_PER_SQRT_H * math.sqrt(dt)
    x = 7e-5 * dt * np.array([0.3, 0.5, 0.8]) + s * rng.standard_normal((n, 3))
    q = 1.0 * units.ARCSEC
    xq = quantise(x, q)
    m = int(2400 * rate)
    ranges = [(k, k + m) for k in range(0, n - m + 1, m)]
    s2, rq, table = noise_from_block_lengths(xq, ranges, dt)
    assert np.allclose(table["quantum"], q)
    assert np.allclose(rq, q / math.sqrt(12))
    assert np.allclose(np.sqrt(s2), s, rtol=0.12)
    # the sample scatter alone would count quantisation as white noise: many times too large
    assert np.all(xq.std(axis=0) > 3 * s)


def test_sanity_refusals(sc, ideal, tmp_path):
    for change, words in (({"dtheta": np.zeros_like(ideal.dtheta)}, "all zero"),
                          ({"dtheta": np.degrees(ideal.dtheta)}, "degrees instead of radians"),
                          ({"dv": ideal.dv / ideal.dt}, "rates instead of increments"),
                          ({"dv": np.broadcast_to(ideal.dv[0], ideal.dv.shape).copy()}, "same in every sample")):
        with pytest.raises(InputError, match=words):
            check_data(replace(ideal, **change))
    bad = ideal.dv.copy()
    bad[100, 1] = np.nan
    with pytest.raises(InputError, match="NaN or inf.*sample 100"):
        check_data(replace(ideal, dv=bad))
    meta = dict(ideal.meta)
    del meta["site"]
    with pytest.raises(InputError, match="site"):
        check_data(replace(ideal, meta=meta))
    seg = {k: list(v) for k, v in ideal.meta["segments"].items()}
    seg["t0"][3] = float("nan")
    with pytest.raises(InputError, match="segments.t0 has NaN"):
        check_data(replace(ideal, meta={**ideal.meta, "segments": seg}))
    assert main(["fit", str(tmp_path), "-o", str(tmp_path / "c.json")]) == 2


def test_unmodelled_bias_instability_is_flagged_and_strict_exits_3(sc, ideal, tmp_path, capsys):
    r = Realism(wobble=0.0)
    d = make_realistic(ideal, 3, r)
    ds = write_dataset(tmp_path / "real.npz", d)
    code = main(["fit", str(ds), "-o", str(tmp_path / "c.json"), "--bias-model", "constant", "--strict"])
    out = capsys.readouterr()
    assert code == 3
    assert "WARNING: accel_stops" in out.out and "--strict" in out.err
    assert (tmp_path / "c.json").exists()


def test_segmentation_matches_the_procedure_and_refuses_a_mismatch(ideal):
    from rins_cal.fit.estimate import segmentation
    rows = segmentation(ideal)
    proc = load_procedure("dwell-zyy-coil")
    assert len(rows) == proc.n_turns
    for r in rows:
        assert abs(r["measured_deg"] - r["angle_deg"]) < 0.2 and r["axis_error_deg"] < 0.5
    seg = ideal.meta["segments"]
    t_turn = np.asarray(seg["t0"])[np.asarray(seg["kind"]) == 1]
    assert np.allclose([r["start"] for r in rows], t_turn, atol=2 * ideal.dt + 0.5)
    # a missing turn: the samples of turn 5 replaced by the stop before it
    d = ideal.dtheta.copy()
    k0, k1 = int(rows[4]["start"] / ideal.dt), int(rows[4]["end"] / ideal.dt) + 1
    d[k0:k1] = d[k0 - (k1 - k0) - 5:k0 - 5]
    with pytest.raises(InputError, match="missing turn"):
        segmentation(replace(ideal, dtheta=d))
    # a wrong angle: the procedure says +90 where the data turned +180
    meta = dict(ideal.meta)
    steps = [dict(s) for s in meta["procedure"]["steps"]]
    steps[1]["angle"] = math.pi / 2
    meta["procedure"] = {**meta["procedure"], "steps": steps}
    with pytest.raises(InputError, match="turn 1 .* turned"):
        segmentation(replace(ideal, meta=meta))
    # a wrong axis
    steps = [dict(s) for s in ideal.meta["procedure"]["steps"]]
    steps[1]["turn"] = "N"
    meta["procedure"] = {**meta["procedure"], "steps": steps}
    with pytest.raises(InputError, match="wrong axis"):
        segmentation(replace(ideal, meta=meta))


# ---------------------------------------------------------------- the turn path's error
def test_end_slopes_are_exact_for_a_full_rate_start_and_uncertain_for_a_ramp():
    from rins_cal.fit.path import _slopes
    t = np.arange(8.0)
    w = math.radians(6.0)
    m, v = _slopes(t, w * t)                       # a turn at full rate from its first instant
    assert np.allclose(m, w, rtol=0, atol=1e-15) and np.all(v < 1e-30)
    # a 1 s ramp at 6 deg/s^2 inside the first sample, then 6 deg/s: the slope at the start (0)
    # and at the end of the ramp (6 deg/s) lie within the ranges whose variance is reported
    y = np.where(t < 1, 0.5 * w * t ** 2, w * (t - 0.5))
    m, v = _slopes(t, y)
    half = np.sqrt(3 * v)
    assert abs(m[0] - 0.0) <= half[0] + 1e-15 and abs(m[1] - w) <= half[1] + 1e-15
    assert half[0] > 0 and half[1] > 0 and np.all(half[3:-1] < 1e-15)


def test_noise_free_accelerometer_turn_blocks_are_not_rejected(shipped_calibration):
    """The shipped dataset (the paper's idealised table: no accelerometer noise, so its noise is
    the floor): the gyros' noise in the measured turn paths moves the accelerometer sums of the
    horizontal-axis turns by 20 x that floor; counted in their covariance, no block is
    down-weighted (before: 2 of them, flagged as spikes)."""
    import json
    doc = json.loads(Path(shipped_calibration).read_text())
    assert doc["consistency"]["rejected"] == []
    assert not any("robust" in w for w in doc["consistency"]["warnings"])


def test_ramps_inside_one_sample_keep_the_accelerometer_turn_blocks_consistent():
    """1 Hz data of 6 deg/s turns with 1 s ramps: the data do not say how the rate changed
    within the sample that holds a ramp; the slopes' uncertainty in the accelerometer turn
    blocks' covariance keeps them within their range (before: the first and last blocks of every
    horizontal-axis turn at 70-100 sigma, rejected)."""
    from rins_cal.fit.validate import realistic_dataset, realistic_options, realistic_scenario
    scn = realistic_scenario(1.0, ramps=True, timing=False).with_(seed=31)
    d, _ = realistic_dataset(scn, load_procedure("dwell-zyy-coil"), 0, wobble=False, field_n=scn.field_n())
    res = fit(d, "default", prior=scn.errors, options=realistic_options(False, "gm"))
    c = res.consistency
    assert [r for r in c["rejected"] if r["sensor"] == "accel"] == []
    g = c["groups"]["accel_turns"]
    assert g["ok"], g


# ---------------------------------------------------------------- the wobble within a block
def test_wobble_within_a_block_matches_a_monte_carlo_of_the_gauss_markov_tilt():
    """The trapezoid rule's error on a Gauss-Markov tilt (what the wobble states at the block
    edges leave in the accelerometer sums), closed form against 4000 simulated paths."""
    from types import SimpleNamespace
    from rins_cal.fit.estimate import wobble_within_blocks
    sigma, tau, T, h = 1.0, 600.0, 300.0, 0.5
    rng = np.random.default_rng(11)
    n, m = 4000, int(T / h)
    phi = math.exp(-h / tau)
    x = np.empty((n, m + 1))
    x[:, 0] = rng.normal(0, sigma, n)
    for k in range(m):
        x[:, k + 1] = phi * x[:, k] + sigma * math.sqrt(1 - phi * phi) * rng.normal(size=n)
    integral = h * (x[:, :-1] + x[:, 1:]).sum(axis=1) / 2      # fine steps: the true integral to 1e-4
    err = integral - T * (x[:, 0] + x[:, -1]) / 2
    from rins_cal import earth
    g = earth.gravity(0.0)
    segs = SimpleNamespace(mat_bs0=np.eye(3)[None])
    st = SimpleNamespace(t_lo=np.array([0.0]), t_hi=np.array([T]), segments=segs, seg=np.array([0]))
    v = wobble_within_blocks(st, sigma, tau, g, np.eye(3))[0]
    assert v[2] == 0.0 and v[0] == pytest.approx(v[1])         # a level IMU: the vertical axis sees no tilt
    # the sample variance of 4000 draws scatters by sqrt(2 / 4000) = 2.2 %
    assert v[0] / g ** 2 == pytest.approx(np.var(err), rel=0.08)


def test_wobble_states_leave_the_accelerometer_stops_within_their_range():
    """1 Hz data on the wobbling base (1 arcsec, 10 min), fitted with the wobble states: the
    accelerometer-stop chi2 is within its range (before: 355 against [181, 314] on this run)."""
    from rins_cal.fit.validate import realistic_dataset, realistic_options, realistic_scenario
    scn = realistic_scenario(1.0, ramps=True, timing=True).with_(seed=31)
    d, _ = realistic_dataset(scn, load_procedure("dwell-zyy-coil"), 1, wobble=True, field_n=scn.field_n())
    res = fit(d, "default", prior=scn.errors, options=realistic_options(True, "gm"))
    g = res.consistency["groups"]["accel_stops"]
    assert g["ok"], g
    assert res.consistency["warnings"] == []
