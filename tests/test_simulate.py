import numpy as np
import pytest

from rins_cal import units
from rins_cal.config import InputError
from rins_cal.dataset import DatasetError, read_dataset, write_dataset
from rins_cal.rotation import quat_to_mat
from rins_cal.scenario import load_scenario
from rins_cal.sensors import SensorErrors
from rins_cal.simulate import simulate


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("jo2023")


def test_error_free_output_is_earth_rate_plus_gravity(scenario):
    d = simulate(scenario, SensorErrors(), duration=2 * 960.0)
    mat_sn = np.transpose(quat_to_mat(d.q_ns), (0, 2, 1))
    stop = d.label >= 0
    w = mat_sn @ scenario.site.w_ie_n * d.dt
    f = mat_sn @ -scenario.site.g_n * d.dt
    assert np.abs(d.dtheta[stop] - w[stop]).max() < 1e-18
    assert np.abs(d.dv[stop] - f[stop]).max() < 1e-15
    # over each turn the increments add up to the 180 deg turn plus the Earth rate
    turn1 = slice(0, 3000)
    total = d.dtheta[turn1].sum(axis=0)
    assert abs(np.linalg.norm(total) - np.pi) < 30.0 * 7.292115e-5  # at most the Earth rate over 30 s


def test_same_seed_bit_identical(scenario):
    a = simulate(scenario, duration=600.0, run=3)
    b = simulate(scenario, duration=600.0, run=3)
    c = simulate(scenario, duration=600.0, run=4)
    assert np.array_equal(a.dtheta, b.dtheta) and np.array_equal(a.dv, b.dv)
    assert not np.array_equal(a.dtheta, c.dtheta)


def test_bias_shows_in_stop(scenario):
    e = SensorErrors(gyro_bias=np.array([1.0, -2.0, 3.0]) * 0.01 * units.DEG_PER_H,
                     accel_bias=np.array([50.0, 0, -50]) * units.UG)
    d = simulate(scenario, e, duration=100.0)
    z = simulate(scenario, SensorErrors(), duration=100.0)
    stop = d.label >= 0
    assert np.allclose((d.dtheta - z.dtheta)[stop] / d.dt, e.gyro_bias, rtol=1e-6, atol=1e-20)
    assert np.allclose((d.dv - z.dv)[stop] / d.dt, e.accel_bias, rtol=1e-9)


def test_dataset_round_trip_exact(tmp_path, scenario):
    d = simulate(scenario, duration=300.0)
    p = write_dataset(tmp_path / "d.npz", d)
    r = read_dataset(p)
    for k in ("dtheta", "dv", "q_ns", "label", "turn"):
        assert np.array_equal(getattr(d, k), getattr(r, k))
    assert r.meta["truth"]["errors"] == d.meta["truth"]["errors"]
    assert r.meta["version"] == 2 and r.meta["n_samples"] == d.n
    with pytest.raises(InputError, match="exists"):
        write_dataset(p, d)


def test_truncated_or_corrupt_dataset_refused(tmp_path, scenario):
    d = simulate(scenario, duration=300.0)
    p = write_dataset(tmp_path / "d.npz", d)
    raw = p.read_bytes()
    (tmp_path / "short.npz").write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        read_dataset(tmp_path / "short.npz")
    bad = bytearray(raw)
    bad[len(raw) // 3] ^= 0xFF
    (tmp_path / "bad.npz").write_bytes(bytes(bad))
    with pytest.raises(DatasetError):
        read_dataset(tmp_path / "bad.npz")


def test_noise_and_labels_do_not_depend_on_chunk(scenario):
    from rins_cal.sensors import SensorErrors
    e = SensorErrors(gyro_arw=1e-6, accel_vrw=1e-5)
    a = simulate(scenario, e, duration=400.0, chunk=1 << 20)
    b = simulate(scenario, e, duration=400.0, chunk=777)
    assert np.array_equal(a.dtheta, b.dtheta) and np.array_equal(a.dv, b.dv)
    assert np.array_equal(a.label, b.label)


def test_every_interval_inside_a_stop_is_labelled(scenario):
    d = simulate(scenario, SensorErrors(), duration=960.0)
    seg = d.meta["segments"]
    n_stop = sum(round(dur * d.rate_hz) for dur, k in zip(seg["duration"], seg["kind"]) if k == 0)
    assert (d.label >= 0).sum() == n_stop


def test_dataset_into_missing_folder_is_a_clear_error(tmp_path, scenario):
    d = simulate(scenario, duration=10.0)
    with pytest.raises(InputError, match="folder does not exist"):
        write_dataset(tmp_path / "nope" / "d.npz", d)


def test_turn_increments_against_extended_precision(scenario):
    """Inside a turn the closed form's cosine and sine come from the angle-addition recurrence
    (re-seeded every 16 samples, seeds from times (k - K) dt + e that lose no digits late in a
    run): against the same closed form in 80-bit arithmetic from the exact sample times the
    velocity and angle increments agree to a few 1e-16 of their size over the whole 2 h, and
    the attitude quaternions to 2e-15, where libm at the rounded times k dt (the former formula)
    was off by up to 7e-11 and 2.4e-14 at the end; a sample across a segment boundary is
    integrated piece by piece from the times since each segment's start, to 1e-12."""
    from rins_cal.simulate import _scheme_timeline, _segment_coefficients

    field = scenario.field_n()
    d = simulate(scenario, SensorErrors(), duration=7200.0, field_n=field, threads=1)
    tl = _scheme_timeline(scenario.scheme, 7200.0, None)
    dt, site = scenario.dt, scenario.site
    mat_bn = np.asarray(scenario.mat_nb).T
    g_n = site.g_n
    coef, gim = _segment_coefficients(tl, np.stack([mat_bn @ site.w_ie_n, mat_bn @ (-g_n), mat_bn @ field,
                                                    mat_bn @ (g_n / np.linalg.norm(g_n))]))
    L = np.longdouble
    k = np.arange(d.n)
    seg = np.searchsorted(tl.t0, k * dt, side="right") - 1
    inside = (tl.rate[seg] != 0) & ((k + 1) * dt <= (tl.t0 + tl.duration)[seg]) & (k * dt >= tl.t0[seg])
    k, seg = k[inside], seg[inside]
    r = tl.rate[seg].astype(L)
    mid = r * ((k.astype(L) + L(0.5)) * L(dt) - tl.t0[seg].astype(L))
    width = 2 * np.sin(r * L(dt) / 2) / r
    ic, is_ = (np.cos(mid) * width)[:, None], (np.sin(mid) * width)[:, None]
    c = coef[seg].astype(L)
    dv = L(dt) * c[:, 1, 0] + ic * c[:, 1, 1] + is_ * c[:, 1, 2]
    dth = L(dt) * (c[:, 0, 0] + gim[seg].astype(L)) + ic * c[:, 0, 1] + is_ * c[:, 0, 2]
    for x, ref in ((d.dv[inside], dv), (d.dtheta[inside], dth)):
        ref = ref.astype(float)
        rel = np.abs(x - ref).max(axis=1) / np.linalg.norm(ref, axis=1)
        assert rel.max() < 2e-15, rel.max()
    assert np.abs(np.linalg.norm(d.q_ns, axis=1) - 1).max() < 1e-15
    # the attitude at the end of each such sample: q_nb (cos h, a sin h) q_bs0, h = r (tb - t0) / 2
    from rins_cal.rotation import mat_to_quat

    q_nb, q_seg, a = mat_to_quat(np.asarray(scenario.mat_nb)), mat_to_quat(tl.mat_bs0[seg]), tl.axis_b[seg]
    half = r * ((k + 1).astype(L) * L(dt) - tl.t0[seg].astype(L)) / 2
    p = np.concatenate([np.cos(half)[:, None], a * np.sin(half)[:, None]], axis=1).astype(float)

    def qmul(x, y):
        return np.stack([x[..., 0] * y[..., 0] - np.sum(x[..., 1:] * y[..., 1:], axis=-1),
                         *(x[..., 0, None] * y[..., 1:] + y[..., 0, None] * x[..., 1:]
                           + np.cross(x[..., 1:], y[..., 1:])).T], axis=-1)

    q_ref = qmul(np.broadcast_to(q_nb, p.shape), qmul(p, q_seg))
    sign = np.sign(np.sum(q_ref * d.q_ns[inside], axis=1))[:, None]
    assert np.abs(d.q_ns[inside] * sign - q_ref).max() < 2e-15
    assert k.max() > 700000                             # the check reaches the end of the run
    # the samples across a segment boundary (turn to stop, stop to turn), piece by piece: at
    # 97.31 Hz no segment of 30 s ends on a sample boundary
    sc = scenario.with_(rate_hz=97.31)
    d = simulate(sc, SensorErrors(), duration=7200.0, field_n=field, threads=1)
    dt = sc.dt
    kk = np.arange(d.n - 1)
    seg = np.searchsorted(tl.t0, kk * dt, side="right") - 1
    ks = kk[(kk + 1) * dt > (tl.t0 + tl.duration)[seg]]
    assert len(ks) > 200 and ks.max() > 690000
    dv_ref = np.zeros((len(ks), 3), dtype=L)
    for i, k in enumerate(ks):
        s0 = np.searchsorted(tl.t0, k * dt, side="right") - 1
        for sg, lo, hi in ((s0, L(k) * L(dt) - L(tl.t0[s0]), L(tl.duration[s0])),
                           (s0 + 1, L(0), L(k + 1) * L(dt) - L(tl.t0[s0 + 1]))):
            rr, cc = L(tl.rate[sg]), coef[sg, 1].astype(L)
            dv_ref[i] += (hi - lo) * cc[0]
            if rr != 0:
                dv_ref[i] += ((np.sin(rr * hi) - np.sin(rr * lo)) * cc[1] - (np.cos(rr * hi) - np.cos(rr * lo)) * cc[2]) / rr
    dv_ref = dv_ref.astype(float)
    # the pieces' times since their segment's start (up to 30 s) carry their ulp, 3.6e-15 s, i.e.
    # 3.5e-13 of a sample; the rounded time k dt late in the run (the former formula) 9e-13 s
    assert (np.abs(d.dv[ks] - dv_ref).max(axis=1) / np.linalg.norm(dv_ref, axis=1)).max() < 1e-12


def test_exact_offsets_are_the_exact_rationals():
    """_turn_tables' e = K dt - t0 from Dekker's exact product: the correctly rounded value the
    exact rationals give, for segment starts on and off the sample grid, small and late."""
    from fractions import Fraction

    from rins_cal.simulate import _exact_offsets

    rng = np.random.default_rng(5)
    for dt in (0.01, 1 / 3, 0.005, 1 / 400, 0.1):
        t0 = np.concatenate([[0.0, 0.3 * dt, 0.5 * dt, 0.7 * dt, dt, 1.5 * dt], rng.uniform(0, 4e5, 300),
                             np.round(rng.uniform(0, 4e5, 300) / dt) * dt, np.arange(1, 200) * 30.0])
        big_k = np.array([round(t) for t in (t0 / dt).tolist()], dtype=float)
        got = _exact_offsets(big_k, dt, t0)
        want = [float(Fraction(int(k)) * Fraction(dt) - Fraction(t)) for k, t in zip(big_k, t0)]
        assert got.tolist() == want


def test_lanes_in_steps_or_in_one_call_give_the_same_data(scenario, monkeypatch):
    """The closed form's chains (gyro run, accelerometer run, encoder) run in steps taken by
    whichever thread is free. Steps of an odd size (across the lanes' blocks, the lost samples,
    the segments), on one thread or two, give the data of the default steps to the bit, and
    progress rises to the end."""
    import rins_cal.simulate as sim
    from rins_cal.timing import Timing
    from rins_cal.turntable import Turntable

    e = SensorErrors(gyro_arw=1e-6, accel_vrw=1e-5, gyro_bi_sigma=1e-7, gyro_bi_tau=50.0, gyro_rrw=1e-9,
                     accel_bi_sigma=1e-5, accel_bi_tau=30.0, accel_rrw=1e-7, gyro_quantum=1e-6, accel_quantum=1e-5)
    kw = dict(duration=200.0, field_n=np.array([0.0, 3e-5, -4e-5]), timing=Timing(jitter=1e-3, drop_rate=2e-3),
              turntable=Turntable(encoder=True, encoder_resolution=1e-5, encoder_noise=1e-6))
    a = simulate(scenario, e, **kw)
    monkeypatch.setattr(sim, "PROGRESS_STEP", 4099)
    seen = []
    b = simulate(scenario, e, progress=lambda done, total: seen.append((done, total)), threads=1, **kw)
    c = simulate(scenario, e, progress=lambda done, total: None, threads=2, **kw)   # chains on two threads
    for k in ("dtheta", "dv", "q_ns", "label", "turn", "t_stamp", "encoder"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
        assert np.array_equal(getattr(a, k), getattr(c, k)), k
    assert a.meta["timing"]["n_dropped"] > 10 and len(a.dtheta) == 20000 - a.meta["timing"]["n_dropped"]
    done = [d for d, _ in seen]
    assert len(seen) > 3 and done == sorted(done) and seen[-1] == (20000, 20000)


def _simulate_in_child(scenario, queue):
    d = simulate(scenario, duration=60.0, threads=2)
    queue.put(d.dtheta.tobytes())


@pytest.mark.skipif(not hasattr(__import__("os"), "fork"), reason="needs fork")
def test_forked_child_simulates_with_its_own_side_thread(scenario):
    """simulate keeps one worker thread per calling thread (simulate._side_pool); a child
    forked after a simulation inherits the object but not the thread: its simulation must
    make a new one and finish (not wait for a thread that is not there), with the same data."""
    import multiprocessing

    parent = simulate(scenario, duration=60.0, threads=2)
    ctx = multiprocessing.get_context("fork")
    queue = ctx.Queue()
    child = ctx.Process(target=_simulate_in_child, args=(scenario, queue))
    child.start()
    try:
        got = queue.get(timeout=120)
    finally:
        child.join(timeout=30)
        if child.is_alive():
            child.kill()
    assert child.exitcode == 0
    assert got == parent.dtheta.tobytes()
