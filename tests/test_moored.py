"""Moored base motion (rins_cal.moored), the independent moving-base truth generator
(rins_cal.moving_truth) and the strapdown on a moving base."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rins_cal import earth, units
from rins_cal.config import InputError
from rins_cal.moored import MooredMotion, Waves, load_motion, motion_from_dict
from rins_cal.moving_truth import kinematics, simulate_moving
from rins_cal.navigate import navigate
from rins_cal.rotation import mat_to_rotvec, quat_to_mat
from rins_cal.scenario import load_scenario
from rins_cal.sensors import SensorErrors
from rins_cal.simulate import simulate


def _w(a, period, phase=0.0):
    return Waves([a], [2 * math.pi / period], [phase])


def _motion(lever=(0.5, 2.0, 4.0)):
    return MooredMotion({"roll": _w(5 * units.DEG, 8.0), "pitch": _w(2 * units.DEG, 6.5, 1.0),
                         "yaw": _w(1 * units.DEG, 11.0, 2.0), "heave": _w(0.5, 7.0), "surge": _w(1.0, 9.0, 0.5),
                         "sway": _w(0.7, 12.0, 1.5)}, np.array(lever), 10.0,
                        mat_nb0=np.array([[0.8, 0.6, 0.0], [-0.6, 0.8, 0.0], [0.0, 0.0, 1.0]]))


def test_derivatives_by_finite_differences():
    mot = load_motion("sea-state-4").with_mean(np.eye(3))
    t = np.linspace(0.0, 300.0, 37)
    h = 1e-4
    s, sp, sm = mot.state(t), mot.state(t + h), mot.state(t - h)
    # w_nb_b: mat_bn(t) dmat_nb/dt = [w x]
    d = np.einsum("nji,njk->nik", s.mat_nb, (sp.mat_nb - sm.mat_nb) / (2 * h))
    w_fd = np.stack([d[:, 2, 1], d[:, 0, 2], d[:, 1, 0]], -1)
    assert np.abs(w_fd - s.w_nb_b).max() < 1e-8 * np.abs(s.w_nb_b).max() + 1e-12
    assert np.abs((sp.pos_n - sm.pos_n) / (2 * h) - s.vel_n).max() < 1e-7
    assert np.abs((sp.vel_n - sm.vel_n) / (2 * h) - s.acc_n).max() < 1e-7
    tr, trp, trm = mot.imu_track(t), mot.imu_track(t + h), mot.imu_track(t - h)
    assert np.abs((trp["w_nb_b"] - trm["w_nb_b"]) / (2 * h) - tr["dw_nb_b"]).max() < 1e-9
    assert np.abs((trp["pos_n"] - trm["pos_n"]) / (2 * h) - tr["vel_n"]).max() < 1e-7
    assert np.abs((trp["vel_n"] - trm["vel_n"]) / (2 * h) - tr["acc_n"]).max() < 1e-7
    # the angles' own convention: small roll about forward (y), right side down
    roll = MooredMotion({"roll": Waves([0.01], [1.0], [math.pi / 2])})
    c = roll.state(np.array([0.0])).mat_nb[0]
    assert c[2, 0] == pytest.approx(-math.sin(0.01)) and abs(c[2, 1]) < 1e-15


def test_sea_state_seeded_stationary():
    a, b = load_motion("sea-state-4"), load_motion("sea-state-4")
    roll = a.channels["roll"]
    assert np.array_equal(roll.amp, b.channels["roll"].amp) and roll.rms == pytest.approx(3 * units.DEG)
    x = roll(np.arange(0.0, 7200.0, 0.5), 0)[0]
    halves = x.reshape(4, -1).std(axis=1)
    assert np.all(np.abs(halves / (3 * units.DEG) - 1) < 0.15)          # stationary: the same RMS in each half hour
    assert np.abs(x).max() <= roll.bound
    m2 = motion_from_dict(a.to_dict())
    t = np.linspace(0, 100, 11)
    assert np.array_equal(m2.state(t).mat_nb, a.state(t).mat_nb)


@pytest.mark.parametrize("text, key", [
    ("[roll]\nsinusoids = [{amplitude = '5 deg', period = '8 s'}]\nwobble = 1\n", "roll.wobble"),
    ("[roll]\nsinusoids = [{amplitude = '5 m', period = '8 s'}]\n", "roll.sinusoids[0].amplitude"),
    ("[heave]\nsinusoids = [{amplitude = '0.5 m', period = '-8 s'}]\n", "heave.sinusoids[0].period"),
    ("[heave]\nsinusoids = [{amplitude = '-0.5 m', period = '8 s'}]\n", "heave.sinusoids[0].amplitude"),
    ("lever_arm = [0, 2, '4 m']\n", "lever_arm"),
    ("[mooring]\nradius = '0 m'\n", "mooring.radius"),
    ("[surge]\nsinusoids = [{amplitude = '20 m', period = '9 s'}]\n[mooring]\nradius = '5 m'\n", "mooring"),
    ("[pitch]\nsea = {rms = '1 deg', peak_period = '0 s'}\n", "pitch.sea.peak_period"),
    ("swell = 3\n", "swell"),
])
def test_bad_motion_files(tmp_path, text, key):
    p = tmp_path / "m.toml"
    p.write_text(text)
    with pytest.raises(InputError) as exc:
        load_motion(p)
    assert exc.value.key == key and exc.value.source == str(p) and exc.value.fix


def test_zero_motion_reproduces_the_static_simulator():
    """The truth generator (quadrature on exact kinematics) against the simulator's closed
    form on a static base, with every sensor error of the scenario."""
    sc = load_scenario("jo2023").with_(rate_hz=10.0)
    e = sc.errors.draw(sc.seed, 3)
    a = simulate_moving(sc, MooredMotion({}), e, run=3, duration=1200.0)
    b = simulate(sc, e, run=3, duration=1200.0)
    assert np.abs(a.dtheta - b.dtheta).max() < 1e-15
    assert np.abs(a.dv - b.dv).max() < 1e-11           # 2e-11 relative: the simulator's turn integrals
    assert np.abs(mat_to_rotvec(quat_to_mat(a.q_ns) @ np.swapaxes(quat_to_mat(b.q_ns), 1, 2))).max() < 1e-13
    assert np.array_equal(a.label, b.label) and np.array_equal(a.turn, b.turn)


def _wobble(mat_nb, freq):
    """A drifting turntable base wobbling at the frequencies ``freq`` (Hz, two a tilt axis), lever arm."""
    from rins_cal.turntable import TurntableBase

    return TurntableBase(mat_nb0=mat_nb, drift=np.array([2.0, -1.0, 0.5]) * units.ARCSEC / 3600,
                         amp=np.array([[3.0, 1.0], [2.0, 0.5], [1.0, 0.2]]) * units.ARCSEC, freq=freq,
                         phase=[[0.1, 1.0], [0.2, 2.0], [0.3, 0.5]], lever_b=[0.1, -0.2, 0.3])


class _AsGeneric:
    """A base motion seen only through the BaseMotion protocol: the simulator then takes its
    node-array path (the motion's numpy ``state`` at every node) instead of the one-pass kernel."""

    def __init__(self, motion):
        self.motion, self.lever_b = motion, motion.lever_b

    def state(self, t):
        return self.motion.state(t)


@pytest.mark.parametrize("which", ["one sinusoid a channel", "sea state", "turntable base"])
def test_one_pass_kernel_is_the_motion_model(which):
    """The compiled moving-base path (rins_cal.kinematics: in the ramped turns and cut samples
    the one-pass quadrature_kernel, block phasors, trigonometry by reference angles, the end
    attitude as a quaternion product; in the stops the block Chebyshev cheb_kernel) against the node-array path
    fed by the motion's own numpy ``state`` (MooredMotion.state, TurntableBase.state: a sine per
    component and node), on ramped turns (samples cut at phase and segment boundaries), 350 s
    into the run (phasor blocks carried from the start): increments and attitudes to 1e-13 of
    their size, the reference's own uncertainty (a time of 350 s carries 6e-14 s of rounding,
    a phase 3e-14 rad)."""
    from rins_cal.turntable import Turntable

    sc = load_scenario("jo2023").with_(rate_hz=100.0)
    if which == "turntable base":
        mot = _wobble(sc.mat_nb, [[0.3, 2.0], [0.7, 3.0], [1.1, 0.0]])
    else:
        mot = (_motion() if which == "one sinusoid a channel" else load_motion("sea-state-4")).with_mean(sc.mat_nb)
    tt = Turntable(accel=3 * units.DEG, jerk=6 * units.DEG, nonorthogonality=5 * units.ARCSEC)
    tl = sc.scheme.timeline(420.0, turntable=tt)
    kw = dict(duration=420.0, timeline=tl, field_n=np.array([2e-5, 3e-5, -4e-5]))
    a = simulate(sc, SensorErrors(), base=mot, **kw)
    b = simulate(sc, SensorErrors(), base=_AsGeneric(mot), **kw)
    late = slice(35000, None)
    for k in ("dtheta", "dv"):
        x, y = getattr(a, k)[late], getattr(b, k)[late]
        assert np.abs(x - y).max() <= 1e-13 * np.abs(y).max(), k
    assert np.abs(mat_to_rotvec(quat_to_mat(a.q_ns) @ np.swapaxes(quat_to_mat(b.q_ns), 1, 2))).max() < 1e-13
    assert np.array_equal(a.label, b.label) and np.array_equal(a.turn, b.turn)
    assert np.all(a.q_ns[:, 0] >= 0) and np.abs(np.linalg.norm(a.q_ns, axis=1) - 1).max() < 1e-15


def test_one_fast_path_agrees_with_the_dense_kinematics():
    """simulate_moving is the simulator's compiled general path; its ideal increments agree
    with moving_truth's plain-numpy quadrature of the same exact kinematics (local level at
    the IMU centre, transport rate) at round-off, lever arm, gimbal turns and all."""
    from rins_cal.moving_truth import ideal_increments

    sc = load_scenario("jo2023").with_(rate_hz=20.0)
    mot = _motion()
    d = simulate_moving(sc, mot, SensorErrors(), duration=200.0)
    tl = sc.scheme.timeline(200.0)
    dth, dv, q, _, _ = ideal_increments(mot, sc.site, d.n, sc.rate_hz, tl)
    assert np.abs(d.dtheta - dth).max() < 2e-17 + 1e-14 * np.abs(dth).max()
    assert np.abs(d.dv - dv).max() < 1e-14 * np.abs(dv).max()
    assert np.abs(mat_to_rotvec(quat_to_mat(d.q_ns) @ np.swapaxes(quat_to_mat(q), 1, 2))).max() < 1e-14
    assert d.meta["motion"]["kind"] == "moored" and "local level" in d.meta["truth"]["frame"]


def test_moving_base_data_do_not_depend_on_chunk_or_threads():
    """The kernels compute every sample alone (two threads take half a chunk each) and the
    phasor anchors are carried block by block from the start of the run: any chunking, one
    thread or two, the same bits."""
    from rins_cal.simulate import simulate

    sc = load_scenario("jo2023").with_(rate_hz=50.0)
    e = sc.errors.draw(sc.seed, 1)
    e.accel_vrw, e.gyro_bi_sigma, e.gyro_bi_tau = 1e-4, 1e-8, 100.0
    mot = load_motion("sea-state-4")
    a = simulate(sc, e, duration=120.0, base=mot, threads=2)
    b = simulate(sc, e, duration=120.0, base=mot, chunk=777, threads=1)
    for k in ("dtheta", "dv", "q_ns", "label", "turn"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


def test_kinematics_against_solve_ivp():
    """Integrate the navigation equations (DOP853) driven by the generator's rate and
    specific force: they must give back the motion's own track and attitude."""
    sc = load_scenario("jo2023")
    site = sc.site
    tl = None                            # the gimbal's own rate is the static simulator's, checked above
    mot = _motion()
    t0, t1 = 5.0, 25.0
    k0 = kinematics(mot, site, np.array([t0]), tl)

    def f(t, y):
        q = y[0:4] / np.linalg.norm(y[0:4])
        v, lat, h = y[4:7], y[7], y[9]
        k = kinematics(mot, site, np.array([t]), tl)
        rm, rn = earth.principal_radii(lat, h)
        w_ie = earth.earth_rate_n(lat)
        w_en = np.array([-v[1] / rm, v[0] / rn, v[0] * math.tan(lat) / rn])
        c = quat_to_mat(q)
        w = k["w_is_s"][0] - c.T @ (w_ie + w_en)
        qd = 0.5 * np.array([-q[1:] @ w, q[0] * w[0] + q[2] * w[2] - q[3] * w[1],
                             q[0] * w[1] + q[3] * w[0] - q[1] * w[2], q[0] * w[2] + q[1] * w[1] - q[2] * w[0]])
        vd = c @ k["f_s"][0] - np.cross(2 * w_ie + w_en, v) + earth.gravity_n(lat, h)
        return np.concatenate([qd, vd, [v[1] / rm, v[0] / (rn * math.cos(lat)), v[2]]])

    from rins_cal.rotation import mat_to_quat
    y0 = np.concatenate([mat_to_quat(k0["mat_ns"][0]), k0["v_n"][0], [k0["lat"][0], k0["lon"][0], k0["h"][0]]])
    sol = solve_ivp(f, (t0, t1), y0, method="DOP853", rtol=1e-11, atol=1e-13)
    k1 = kinematics(mot, site, np.array([t1]), tl)
    y = sol.y[:, -1]
    rm, rn = earth.principal_radii(site.lat, site.alt)
    assert abs(y[7] - k1["lat"][0]) * rm < 2e-6 and abs(y[8] - k1["lon"][0]) * rn * math.cos(site.lat) < 2e-6
    assert abs(y[9] - k1["h"][0]) < 2e-6
    assert np.abs(y[4:7] - k1["v_n"][0]).max() < 1e-7
    assert np.abs(mat_to_rotvec(quat_to_mat(y[0:4] / np.linalg.norm(y[0:4])) @ k1["mat_ns"][0].T)).max() < 1e-10


def test_strapdown_on_a_moving_base_without_errors():
    """Error-free IMU on a rolling, heaving, surging base with a lever arm and the gimbal
    turning: the strapdown follows the true track. The only non-round-off term is the
    trapezoidal position rule's -T^2/12 (a(t) - a(0)) (bounded, it does not accumulate)."""
    sc = load_scenario("jo2023").with_(rate_hz=100.0)
    mot = _motion()
    d = simulate_moving(sc, mot, SensorErrors(), duration=300.0)
    r = navigate(d, vertical="reference")
    T = 2.0 / sc.rate_hz
    a_max = np.abs(mot.imu_track(np.linspace(0, 300, 3001))["acc_n"][:, :2]).max()
    assert np.abs(r.pos_err).max() < T ** 2 / 12 * 2 * a_max + 2e-5
    assert np.abs(r.att_err).max() < 1e-10
    v_true = kinematics(mot, sc.site, r.time[-1:])["v_n"][0]
    assert np.abs(r.vel_n[-1, :2] - v_true[:2]).max() < 1e-6
    # with the vertical channel held at the mean sea level, the heave enters the Coriolis
    # term: a bounded error of 2 W cos L v_U / w_heave in velocity
    rh = navigate(d, vertical="held")
    assert 1e-4 < np.abs(rh.pos_err).max() < 0.05


@pytest.mark.slow
def test_strapdown_moving_base_10h_stays_at_the_algorithm_floor():
    """10 h at 20 Hz on the moored preset, error-free: the position error stays bounded at
    the algorithm's floor (at 20 Hz the coning / sculling truncation of the 8 s roll adds
    to the trapezoidal T^2/12 term, millimetres), no growth from the first hour to the
    last, the attitude at round-off."""
    sc = load_scenario("jo2023").with_(rate_hz=20.0)
    mot = load_motion("moored-5deg-8s")
    d = simulate_moving(sc, mot, SensorErrors(), duration=36000.0)
    r = navigate(d, vertical="reference")
    T = 2.0 / sc.rate_hz
    a_max = np.abs(mot.with_mean(np.eye(3)).imu_track(np.linspace(0, 600, 6001))["acc_n"][:, :2]).max()
    floor = T ** 2 / 12 * 2 * a_max
    first = np.abs(r.pos_err[r.time <= 3600]).max()
    last = np.abs(r.pos_err[r.time >= 32400]).max()
    assert first < 10 * floor and last < 1.5 * first + 1e-5
    assert np.abs(r.att_err).max() < 1e-8          # 6e-9 rad: the coning truncation of the roll at 20 Hz


@pytest.mark.slow
def test_moving_base_simulation_and_strapdown_10h_100hz(moored_nav_10h):
    """10 h at 100 Hz (3.6 M samples) on the moored preset, error-free, through the one fast
    moving-base path and the strapdown (rins_cal.navigate, vertical from the reference; the
    run is the session's ``moored_nav_10h``, shared with ``test_moored_strapdown.py``).

    Bounds, as measured (load 10 on 2 cores: 42 s simulation, 67 s navigation): the attitude
    error stays at 2.8e-11 rad and does not grow from the first hour to the last; that is the
    strapdown's two-subsample coning truncation for the 8 s roll (1/125 of the 6e-9 rad the
    20 Hz test sees: it scales with (w T)^3), not the simulator, whose increments agree with
    the independent quadrature to 1e-14 relative. The position error stays at 2.5 times the
    trapezoidal position rule's floor T^2/12 * 2 a_max (3.7e-5 m at 100 Hz), bounded."""
    sc, mot, r = moored_nav_10h
    T = 2.0 / sc.rate_hz
    a_max = np.abs(mot.with_mean(np.eye(3)).imu_track(np.linspace(0, 600, 6001))["acc_n"][:, :2]).max()
    floor = T ** 2 / 12 * 2 * a_max
    first, last = r.time <= 3600, r.time >= 32400
    att = np.abs(r.att_err)
    assert att.max() < 1e-10
    assert att[last].max() < 1.5 * att[first].max() + 1e-12
    pos = np.abs(r.pos_err)
    assert pos.max() < 5 * floor
    assert pos[last].max() < 1.5 * pos[first].max() + 1e-6


def test_navigator_track_equals_the_truth_track():
    """The navigator's compiled reference track (sinusoids started exactly at each block
    and carried by tabulated angle sums, the angles' sines by series, the lever arm turned
    elementwise) and the motion's elementwise position against the full kinematics of
    rins_cal.moving_truth.reference_track, on the random sea state (192 sinusoids) and
    the moored preset over a chunk of 65 536 samples at 100 Hz (found: 4.5e-13 m)."""
    from rins_cal.moving_truth import reference_track
    from rins_cal.navigate import _track
    sc = load_scenario("jo2023")
    site = sc.site
    for mot in (load_motion("sea-state-4").with_mean(sc.mat_nb), _motion(), load_motion("moored-5deg-8s")):
        t0, h, n = 1234.5, 0.01, 1 << 16
        t = t0 + np.arange(n) * h
        ref = reference_track(mot, site, t)
        got = _track(mot, (site.lat, site.lon, site.alt), t0, h, n)
        rm, rn = earth.principal_radii(site.lat, site.alt)
        assert np.abs((got[:, 0] - ref[:, 0]) * rm).max() < 3e-12
        assert np.abs((got[:, 1] - ref[:, 1]) * rn).max() < 3e-12
        assert np.abs(got[:, 2:] - ref[:, 2:]).max() < 3e-12
        p, v = mot.imu_position(t[:5000])
        tr = mot.imu_track(t[:5000])
        assert np.abs(p - tr["pos_n"]).max() < 1e-14 and np.abs(v - tr["vel_n"]).max() < 1e-14


def _ideal(sc, tl, base, k0, m, method, threads=1):
    from rins_cal.kinematics import QuadraturePath
    from rins_cal.simulate import _phase_tables

    site, field, mat_nb = sc.site, np.array([2e-5, 3e-5, -4e-5]), sc.mat_nb
    g = site.g_n
    vecs = np.stack([mat_nb.T @ site.w_ie_n, -mat_nb.T @ g, mat_nb.T @ field, mat_nb.T @ (g / np.linalg.norm(g))])
    qp = QuadraturePath(tl, _phase_tables(tl), base, vecs, mat_nb, base.lever_b, site, field, sc.dt, m, threads,
                        method=method)
    out = np.empty((m, 4, 3)), np.empty((m, 4)), np.empty(m, np.int8), np.empty(m, np.int16)
    qp.ideal(k0, m, *out)
    qp.close()
    return qp.plan, out


@pytest.mark.parametrize("which", ["moored, constant-rate turns", "moored, ramped turns", "sea state",
                                   "turntable base"])
def test_block_chebyshev_equals_the_direct_kernel(which):
    """The block Chebyshev path (rins_cal.kinematics.cheb_kernel: the exact physics at the
    Chebyshev points of blocks of 0.5 to 4 s, the integrals and the attitude from the interpolant)
    against the direct kernel (the physics at every Gauss-Legendre node and sample end),
    6000 samples from 300 s into the run: every integral (w, f, B, u) to 2e-15 of its size in
    the stops; in the turns to 1e-14, the two paths' different roundings of the time (the turn
    angle rate x t carries 6e-14 s x rate of rounding at 300 s); the labels equal."""
    from rins_cal.kinematics import CHEB_TOL
    from rins_cal.turntable import Turntable

    sc = load_scenario("jo2023").with_(rate_hz=100.0)
    tt = None
    if which == "turntable base":
        # bench_kinematics' wobble plus a lever arm (at a few Hz the direct kernel's 3-point rule
        # itself is off by (w dt)^6 / 2e6 of the wobble's rate: 2e-11 at 3 Hz, 100 Hz)
        mot = _wobble(sc.mat_nb, [[0.2, 0.5], [0.35, 0.45], [0.5, 0.0]])
    else:
        mot = (load_motion("sea-state-4") if which == "sea state" else _motion()).with_mean(sc.mat_nb)
    if which != "moored, constant-rate turns":
        tt = Turntable(accel=3 * units.DEG, jerk=6 * units.DEG, nonorthogonality=5 * units.ARCSEC)
    k0, m = 30000, 6000
    tl = sc.scheme.timeline((k0 + m + 1) * sc.dt, turntable=tt)
    plan, a = _ideal(sc, tl, mot, k0, m, "auto")
    _, b = _ideal(sc, tl, mot, k0, m, "direct")
    assert plan is not None and plan[2] <= CHEB_TOL
    stop = (tl.kind == 0)[np.searchsorted(tl.t0, (k0 + np.arange(m)) * sc.dt, side="right") - 1]
    for v in range(4):
        scale = np.abs(b[0][:, v]).max()
        d = np.abs(a[0][:, v] - b[0][:, v]).max(axis=1)
        assert d[stop].max() <= 2e-15 * scale, (v, d[stop].max() / scale)
        # in a ramp the gimbal's rate theta'(t) carries the time's rounding too (ulp(t) x the
        # angular acceleration, over a sample: 3e-17 rad at 3 deg/s^2, 300 s; both paths round t)
        ramp = 4 * 3 * units.DEG * np.spacing((k0 + m) * sc.dt) * sc.dt if (tt is not None and v == 0) else 0.0
        assert d.max() <= 1e-14 * scale + ramp, (v, d.max() / scale)
    assert np.abs(a[1] - b[1]).max() < 1e-14
    assert np.all(a[1][:, 0] >= 0) and np.abs(np.linalg.norm(a[1], axis=1) - 1).max() < 1e-15
    assert np.array_equal(a[2], b[2]) and np.array_equal(a[3], b[3])


def test_block_chebyshev_plan_falls_back_when_the_bound_fails():
    """A base too fast for the sample rate (a 4 Hz wobble sampled at 10 Hz) has no block
    length whose bound holds: the direct kernel runs; a slow one at 100 Hz gets a plan."""
    from rins_cal.kinematics import _channel_tables, chebyshev_plan
    from rins_cal.turntable import TurntableBase

    fast = TurntableBase(amp=[1e-3, 1e-3, 1e-3], freq=[4.0, 4.0, 4.0])
    _, amp, omega, _, start, drift, _, _ = _channel_tables(fast)
    assert chebyshev_plan(amp, omega, start, drift, 0.1) is None
    _, amp, omega, _, start, drift, _, _ = _channel_tables(_motion())
    assert chebyshev_plan(amp, omega, start, drift, 0.01) is not None


def test_parts_equal_the_ideal_increments():
    """QuadraturePath.parts (the chunk's in-order preparation now, its halves as callables run
    in any order, as the simulator's chains run them) gives the bits of ideal() for any
    threads or chunking."""
    from rins_cal.kinematics import QuadraturePath
    from rins_cal.simulate import _phase_tables

    sc = load_scenario("jo2023").with_(rate_hz=100.0)
    mot = _motion().with_mean(sc.mat_nb)
    tl = sc.scheme.timeline(100.0)
    vecs = np.zeros((4, 3))
    field = np.array([2e-5, 3e-5, -4e-5])
    n = 10000
    res = []
    for threads, chunk, how in ((1, n, "ideal"), (2, 3000, "ideal"), (1, 4096, "parts"), (1, 1000, "reversed")):
        qp = QuadraturePath(tl, _phase_tables(tl), mot, vecs, sc.mat_nb, mot.lever_b, sc.site, field, sc.dt, chunk,
                            threads)
        out = np.empty((n, 4, 3)), np.empty((n, 4)), np.empty(n, np.int8), np.empty(n, np.int16)
        later = []
        halves = []
        for k0, m in QuadraturePath.chunks(n, chunk):
            sl = slice(k0, k0 + m)
            if how == "ideal":
                qp.ideal(k0, m, *(x[sl] for x in out))
                continue
            parts = qp.parts(k0, m, *(x[sl] for x in out))
            assert 1 <= len(parts) <= 2            # two halves meeting at a block boundary where the chunk has one
            halves.append(len(parts))
            later += parts
        for fn in (later[::-1] if how == "reversed" else later):
            fn()
        assert how == "ideal" or 2 in halves          # the block Chebyshev path, split
        qp.close()
        res.append(out)
    for r in res[1:]:
        assert all(np.array_equal(a, b) for a, b in zip(res[0], r))


def test_chunks_cover_the_run_with_a_small_last_chunk():
    """QuadraturePath.chunks: consecutive, covering n, the last at most an eighth of a chunk."""
    from rins_cal.kinematics import QuadraturePath

    for n, chunk in ((720000, 65536), (65536, 65536), (65537, 65536), (100, 65536), (131072, 4096), (9, 8)):
        b = QuadraturePath.chunks(n, chunk)
        assert b[0][0] == 0 and all(a[0] + a[1] == c[0] for a, c in zip(b, b[1:]))
        assert b[-1][0] + b[-1][1] == n and all(0 < m <= chunk for _, m in b)
        if len(b) > 1:
            assert b[-1][1] <= max(1, chunk // 8)


def test_folded_rows_equal_the_plain_map_and_its_mirror():
    """The mirror-pair form of the block interpolant's maps (rins_cal.kinematics._folded,
    _fold): U @ even + D @ odd is the row applied to the node values, U @ even - D @ odd the
    row with its weights reversed (the mirror sample), for odd and even node counts."""
    from rins_cal.kinematics import _fold, _folded

    rng = np.random.default_rng(5)
    for nn in (7, 8, 23):
        w = rng.standard_normal((5, nn))
        x = rng.standard_normal((nn, 16))
        u, d = _folded(w)
        h = nn // 2
        xe, xo = np.zeros((12, nn - h)), np.zeros((12, h))
        qe, qo = np.zeros((4, nn - h)), np.zeros((4, h))
        _fold(x, xe, xo, qe, qo)
        even, odd = np.vstack([xe, qe]).T, np.vstack([xo, qo]).T
        assert np.allclose(u @ even + d @ odd, w @ x, rtol=0, atol=1e-13)
        assert np.allclose(u @ even - d @ odd, w[:, ::-1] @ x, rtol=0, atol=1e-13)


def test_errors_kernel_draws_in_sample_order_across_batches():
    """errors_kernel draws its white noise NOISE_BATCH samples at a time: the noise equals
    numpy's standard_normal((m, 3)) of each generator (the same stream sample by sample),
    for chunks that are not multiples of the batch, and the deterministic part is G w + b dt."""
    from rins_cal import pcg
    from rins_cal.kinematics import NOISE_BATCH, errors_kernel

    m = 2 * NOISE_BATCH + 77
    rng = np.random.default_rng(2)
    integ = rng.standard_normal((m, 4, 3)) * 1e-3
    gm = np.eye(3) + 1e-4 * rng.standard_normal((3, 3))
    am = np.eye(3) + 1e-4 * rng.standard_normal((3, 3))
    bg, ba = 1e-7 * rng.standard_normal(3), 1e-4 * rng.standard_normal(3)
    z = np.zeros((3, 3))
    dth, dv = np.empty((m, 3)), np.empty((m, 3))
    # the streams as the simulator hands them to its kernels (rins_cal.pcg.stream: numpy's numbers)
    rg, ra = pcg.stream(np.random.default_rng(11)), pcg.stream(np.random.default_rng(12))
    for k0, k1 in ((0, 300), (300, 300 + NOISE_BATCH + 1), (300 + NOISE_BATCH + 1, m)):
        errors_kernel(k1 - k0, 0.01, integ[k0:k1], gm, bg, z, z, np.zeros(3), 0.0, 0.0, am, ba, rg, 2e-8, ra, 3e-6,
                      dth[k0:k1], dv[k0:k1])
    ng = np.random.default_rng(11).standard_normal((m, 3)) * 2e-8
    na = np.random.default_rng(12).standard_normal((m, 3)) * 3e-6
    assert np.allclose(dth - ng, integ[:, 0] @ gm.T + bg * 0.01, rtol=0, atol=1e-18)
    assert np.allclose(dv - na, integ[:, 1] @ am.T + ba * 0.01, rtol=0, atol=1e-15)
    # the noise alone: bit for bit
    errors_kernel(m, 0.01, np.zeros((m, 4, 3)), z, np.zeros(3), z, z, np.zeros(3), 0.0, 0.0, z, np.zeros(3),
                  pcg.stream(np.random.default_rng(11)), 2e-8, pcg.stream(np.random.default_rng(12)), 3e-6, dth, dv)
    assert np.array_equal(dth, ng) and np.array_equal(dv, na)


def test_split_errors_stage_gives_the_composed_numbers():
    """gyro_errors_kernel and accel_errors_kernel (each triad's errors stage, run on two threads)
    give the numbers of errors_kernel followed by triad_kernel on each triad, bit for bit, with
    the thermal lag, white noise, processes and both quantisers, and carry the same states."""
    from rins_cal import pcg
    from rins_cal.kinematics import accel_errors_kernel, errors_kernel, gyro_errors_kernel
    from rins_cal.processes import ProcessState, TriadProcess, triad_kernel

    m, dt = 1500, 0.01
    rng = np.random.default_rng(3)
    integ = rng.standard_normal((m, 4, 3)) * 1e-3
    gm, am, gth = (np.eye(3) + 1e-4 * rng.standard_normal((3, 3)) for _ in range(3))
    bg, ba, sm = 1e-7 * rng.standard_normal(3), 1e-4 * rng.standard_normal(3), 1e-6 * rng.standard_normal((3, 3))

    def triad(sigma, white, quantum, dith):
        proc = TriadProcess.of(sigma, 30.0, sigma * 1e-2, quantum, dt)
        st = ProcessState()
        st.remainder[:] = 0.3 * quantum
        # the streams as the simulator hands them to the kernels (rins_cal.pcg.stream): the
        # kernels' own specialisations, compiled once for the simulator and cached
        return [pcg.stream(np.random.default_rng(7)), proc.innovations(white), st.cov, st.xhat, quantum, dith,
                st.remainder, st.dither, pcg.stream(np.random.default_rng(8))]

    for dith in (False, True):
        old_g, old_a = triad(1e-7, 1e-6, 5e-6, dith), triad(1e-5, 1e-5, 1e-5, False)
        new_g, new_a = triad(1e-7, 1e-6, 5e-6, dith), triad(1e-5, 1e-5, 1e-5, False)
        ts_old, ts_new = np.array([0.1, 0.2, 9.7]), np.array([0.1, 0.2, 9.7])
        d_old, v_old, d_new, v_new = (np.empty((m, 3)) for _ in range(4))
        errors_kernel(m, dt, integ, gm, bg, sm, gth, ts_old, 0.99, 5.0, am, ba, old_g[0], 0.0, old_a[0], 0.0,
                      d_old, v_old)
        triad_kernel(d_old, *old_g)
        triad_kernel(v_old, *old_a)
        for k0, k1 in ((0, 700), (700, m)):        # in two chunks: the states carried
            gyro_errors_kernel(k1 - k0, dt, integ[k0:k1], gm, bg, sm, gth, ts_new, 0.99, 5.0, new_g[0], 0.0,
                               d_new[k0:k1], True, *new_g[1:])
            accel_errors_kernel(k1 - k0, dt, integ[k0:k1], am, ba, new_a[0], 0.0, v_new[k0:k1], True, *new_a[1:])
        assert np.array_equal(d_old, d_new) and np.array_equal(v_old, v_new)
        assert np.array_equal(ts_old, ts_new)
        for a, b in zip(old_g[2:] + old_a[2:], new_g[2:] + new_a[2:]):
            if isinstance(a, np.ndarray):
                assert np.array_equal(a, b)


def test_moving_base_every_new_error_with_drops_same_on_one_or_two_threads():
    """The general path with every new sensor error (the gyro's errors stage on the kinematics'
    second thread), time-stamp jitter and dropped samples (the compactor waits for the gyro's
    rows): one thread or two, any chunk, the same bits."""
    from rins_cal.timing import Timing

    sc = load_scenario("jo2023").with_(rate_hz=50.0)
    e = sc.errors.draw(sc.seed, 1)
    e.accel_vrw, e.gyro_bi_sigma, e.gyro_bi_tau, e.gyro_rrw = 1e-4, 1e-8, 100.0, 1e-10
    e.accel_bi_sigma, e.accel_bi_tau, e.accel_rrw = 1e-5, 60.0, 1e-7
    e.gyro_quantum, e.accel_quantum, e.gyro_quantiser = 7e-6, 1e-5, "dithered"
    mot = load_motion("moored-5deg-8s")
    kw = dict(duration=120.0, base=mot, timing=Timing(jitter=1e-3, drop_rate=2e-3))
    a = simulate(sc, e, chunk=1024, threads=2, **kw)      # chunks overlapping the next one's kinematics
    b = simulate(sc, e, chunk=777, threads=1, **kw)
    assert a.meta["timing"]["n_dropped"] > 3
    for k in ("dtheta", "dv", "q_ns", "label", "turn", "t_stamp"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k


@pytest.mark.parametrize("kind", ["moored", "turntable"])
def test_general_path_lost_samples_are_the_full_runs_rows_left_out(kind):
    """The quadrature path leaves the lost samples out as each chain writes its pieces (no row
    moved afterwards): the kept rows of every channel are the rows of the same run without
    losses at the stamped sample numbers, with losses at chunk edges and back to back (2 %),
    for any chunk and thread count."""
    from rins_cal.timing import Timing
    from rins_cal.turntable import Turntable, TurntableBase

    sc = load_scenario("jo2023").with_(rate_hz=50.0)
    e = sc.errors.draw(sc.seed, 2)
    e.accel_vrw, e.gyro_bi_sigma, e.gyro_bi_tau = 1e-4, 1e-8, 100.0
    e.gyro_quantum, e.accel_quantum = 7e-6, 1e-5
    if kind == "moored":
        kw = dict(base=load_motion("moored-5deg-8s"))
    else:
        kw = dict(base=TurntableBase(mat_nb0=sc.mat_nb, amp=[2 * units.ARCSEC, 1 * units.ARCSEC, 0.0],
                                     freq=[0.3, 0.5, 0.0]),
                  turntable=Turntable(accel=3 * units.DEG, jerk=6 * units.DEG, encoder=True,
                                      encoder_resolution=0.36 * units.ARCSEC, encoder_noise=0.2 * units.ARCSEC))
    kw.update(duration=300.0, field_n=np.array([0.0, 3e-5, -4e-5]))
    full = simulate(sc, e, timing=Timing(jitter=1e-3), **kw)
    lossy = Timing(jitter=1e-3, drop_rate=0.02)
    runs = [simulate(sc, e, timing=lossy, chunk=chunk, threads=th, **kw) for chunk, th in ((997, 2), (4096, 1))]
    d = runs[0]
    k = np.round(d.t_stamp * sc.rate_hz).astype(int) - 1          # jitter < dt/2: the sample numbers
    n_lost = d.meta["timing"]["n_dropped"]
    assert n_lost > 200 and len(k) == 15000 - n_lost and np.any(np.diff(k) > 2)   # some back to back
    names = ["dtheta", "dv", "q_ns", "label", "turn", "t_stamp"] + (["encoder"] if kind == "turntable" else [])
    for name in names:
        assert np.array_equal(getattr(d, name), getattr(full, name)[k]), name
        assert np.array_equal(getattr(runs[1], name), getattr(d, name)), name


@pytest.mark.parametrize("name", ["moored-5deg-8s", "sea-state-4"])
def test_attitude_is_the_states_attitude(name):
    """MooredMotion.attitude (what the simulator asks for its start attitude) gives the bits of
    state(t).mat_nb, about the mean and without one."""
    for mot in (load_motion(name), load_motion(name).with_mean(load_scenario("jo2023").mat_nb)):
        t = np.linspace(0.0, 3600.0, 997)
        assert np.array_equal(mot.attitude(t), mot.state(t).mat_nb)
