"""Turntable and gimbal motion: ramped turns, the general (quadrature) path of the simulator on
any moving base, encoders, axis non-orthogonality (rins_cal.turntable, rins_cal.kinematics)."""
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rins_cal import units
from rins_cal.motion import BaseState
from rins_cal.navigate import attitude_error, navigate
from rins_cal.rotation import AXES, axis_rotation, quat_to_mat
from rins_cal.scenario import load_scenario
from rins_cal.sensors import SensorErrors
from rins_cal.simulate import simulate
from rins_cal.turntable import Turntable, TurntableBase, turn_profile

FIELD = np.array([0.0, 3e-5, -4e-5])
DEG = units.DEG


@pytest.fixture(scope="module")
def scenario():
    return load_scenario("jo2023")


# ------------------------------------------------------------------ profiles

@pytest.mark.parametrize("angle, rate, accel, jerk", [
    (math.pi, 6 * DEG, 3 * DEG, 0.0),            # trapezoid
    (-math.pi, 6 * DEG, 3 * DEG, 0.0),
    (0.5 * DEG, 6 * DEG, 3 * DEG, 0.0),          # triangular
    (math.pi, 6 * DEG, 3 * DEG, 6 * DEG),        # jerk-limited, accel reached
    (math.pi / 2, 10 * DEG, 2 * DEG, 50 * DEG),
    (-0.3 * DEG, 6 * DEG, 3 * DEG, 1 * DEG),     # jerk-limited, the ramps overlap
])
def test_profile_reaches_the_commanded_angle_within_limits(angle, rate, accel, jerk):
    p = turn_profile(angle, rate, accel, jerk)
    tt = np.linspace(0, p.duration, 20001)
    th = p.angle_at(tt)
    w = p.rate_at(tt[:-1])
    assert p.angle_at(p.duration) == angle                 # the stop after it is the commanded one
    # the last phase ends at the commanded angle to round-off, at rest
    c, x = p.coef[-1], p.duration - p.t[-1]
    end = c[0] + x * (c[1] + x * (c[2] + x * c[3]))
    assert abs(end - angle) < 1e-14 * abs(angle)              # round-off of the phase sums (8e-15 seen)
    assert abs(c[1] + x * (2 * c[2] + 3 * x * c[3])) < 1e-12 * rate
    assert np.all(np.abs(w) <= rate * (1 + 1e-12))
    assert np.all(np.sign(w[np.abs(w) > 1e-15]) == np.sign(angle))  # monotone
    acc = np.diff(w) / np.diff(tt[:-1])
    assert np.all(np.abs(acc) <= accel * (1 + 1e-6))
    assert np.all(np.diff(th) * np.sign(angle) >= -1e-15)
    if jerk > 0:
        assert np.all(np.abs(6 * p.coef[:, 3]) <= jerk * (1 + 1e-9))
        assert np.all(np.abs(np.diff(acc) / np.diff(tt[:-2])) <= jerk * (1 + 1e-3))
    # continuity of angle and rate at every phase boundary
    for i in range(1, len(p.t)):
        x = p.t[i] - p.t[i - 1]
        c = p.coef[i - 1]
        assert c[0] + x * (c[1] + x * (c[2] + x * c[3])) == pytest.approx(p.coef[i, 0], abs=1e-15)
        assert c[1] + x * (2 * c[2] + 3 * x * c[3]) == pytest.approx(p.coef[i, 1], abs=1e-15)


def test_trapezoid_duration():
    p = turn_profile(math.pi, 6 * DEG, 3 * DEG)
    assert p.duration == pytest.approx(32.0)
    assert turn_profile(math.pi, 6 * DEG, 3 * DEG, 6 * DEG).duration == pytest.approx(32.5)
    with pytest.raises(ValueError):
        Turntable(jerk=1.0)


# ------------------------------------------------------------------ the simulator on ramped turns

def test_ramped_turns_reach_the_commanded_attitudes(scenario):
    tt = Turntable(accel=3 * DEG, jerk=6 * DEG)
    d = simulate(scenario, SensorErrors(), duration=2000.0, field_n=FIELD, turntable=tt)
    nominal = simulate(scenario, SensorErrors(), duration=2000.0, field_n=FIELD)
    mat_ns = quat_to_mat(d.q_ns)
    stops = d.label >= 0
    want = np.einsum("ij,kjl->kil", scenario.mat_nb, np.array(d.meta["stop_attitudes"])[d.label[stops]])
    assert np.abs(mat_ns[stops] - want).max() < 1e-15
    # the stops hold the same attitudes as the constant-rate table, just later
    assert sorted(set(d.label[stops])) == sorted(set(nominal.label[nominal.label >= 0]))
    # the increments of a whole turn add up to the turn (plus the Earth rate)
    seg = d.meta["segments"]
    k0, k1 = (round(seg["t0"][i] * d.rate_hz) for i in (0, 1))
    total = d.dtheta[k0:k1].sum(axis=0)
    assert abs(np.linalg.norm(total) - math.pi) < 33 * 7.3e-5


def test_zero_error_strapdown_returns_on_ramped_turns(scenario):
    """Trapezoidal turns (3 deg/s^2, phases on whole even samples), 3 h: the strapdown on the
    error-free increments keeps the attitude at round-off (1.6e-13 rad seen; 3.5e-14 on the
    constant-rate table). The velocity keeps 7e-10 m/s (7e-15 of the integrated specific
    force; 2.7e-11 at constant rate): the two-subsample sculling terms are exact for a constant
    rate only, and the ramps change the rate within an update."""
    tt = Turntable(accel=3 * DEG)
    d = simulate(scenario, SensorErrors(), duration=3 * 3600.0, field_n=FIELD, turntable=tt)
    res = navigate(d)
    assert np.abs(res.att_err).max() < 1e-12            # rad
    assert np.abs(res.pos_err).max() < 5e-6             # m (1.4e-6 seen)
    total_dv = np.abs(d.dv).sum()
    assert np.abs(res.vel_n).max() < 2e-14 * total_dv
    # back in the start attitude after each full cycle of ramped turns, at round-off
    k = np.round(res.time * d.rate_hz).astype(int) - 1
    true_err = np.linalg.norm(attitude_error(d.q_ns[np.maximum(k, 0)], d.q_ns0), axis=1)
    back = np.flatnonzero((k > 0) & (true_err < 1e-9) & (res.time > 1000.0))
    assert len(back) > 100
    att = attitude_error(res.q_ns[back], np.broadcast_to(d.q_ns0, (len(back), 4)))
    assert np.abs(att).max() < 1e-12


# ------------------------------------------------------------------ the general path, independently

class _Ship:
    """A rolling, pitching, yawing, heaving and surging base (degrees, metres), written from
    its angles; rates and accelerations exact (checked by finite differences below)."""

    def __init__(self, lever):
        self.lever_b = np.asarray(lever, dtype=float)
        self.a = np.array([8.0, 3.0, 2.0]) * DEG       # roll, pitch, yaw amplitudes
        self.w = 2 * np.pi / np.array([9.0, 7.0, 13.0])
        self.ph = np.array([0.3, 1.1, -0.4])
        self.heave, self.surge, self.wh = 1.5, 0.8, 2 * np.pi / 8.0

    def angles(self, t):
        t = np.asarray(t, dtype=float)[:, None]
        return (self.a * np.sin(self.w * t + self.ph), self.a * self.w * np.cos(self.w * t + self.ph),
                -self.a * self.w ** 2 * np.sin(self.w * t + self.ph))

    def mat(self, t):
        e, _, _ = self.angles(t)
        return (axis_rotation(AXES["U"], e[:, 2]) @ axis_rotation(AXES["N"], e[:, 1])
                @ axis_rotation(AXES["E"], e[:, 0]))

    def pos(self, t):
        t = np.asarray(t, dtype=float)
        return np.stack([self.surge * np.sin(self.wh * t), 0.3 * self.surge * np.cos(self.wh * t),
                         self.heave * np.sin(self.wh * t + 0.5)], axis=1)

    def state(self, t):
        t = np.atleast_1d(np.asarray(t, dtype=float))
        e, de, dde = self.angles(t)
        rx = axis_rotation(AXES["E"], e[:, 0])
        ry = axis_rotation(AXES["N"], e[:, 1])
        ex, ey, ez = AXES["E"], AXES["N"], AXES["U"]
        # mat_nb = Rz Ry Rx: w_b = Rx^T (Ry^T ez yaw' + ey pitch') + ex roll'
        v = np.einsum("nji,j->ni", ry, ez) * de[:, 2:3] + ey * de[:, 1:2]
        w = np.einsum("nji,nj->ni", rx, v) + ex * de[:, 0:1]
        # derivative: d(Ry^T ez y') = Ry^T ez y'' - p' ey x (Ry^T ez y'); d(Rx^T u) = Rx^T u' - r' ex x Rx^T u
        u1 = np.einsum("nji,j->ni", ry, ez) * de[:, 2:3]
        du = np.einsum("nji,j->ni", ry, ez) * dde[:, 2:3] - np.cross(ey * de[:, 1:2], u1) + ey * dde[:, 1:2]
        rxu = np.einsum("nji,nj->ni", rx, v)
        dw = np.einsum("nji,nj->ni", rx, du) - np.cross(ex * de[:, 0:1], rxu) + ex * dde[:, 0:1]
        wh = self.wh
        vel = np.stack([self.surge * wh * np.cos(wh * t), -0.3 * self.surge * wh * np.sin(wh * t),
                        self.heave * wh * np.cos(wh * t + 0.5)], axis=1)
        acc = np.stack([-self.surge * wh ** 2 * np.sin(wh * t), -0.3 * self.surge * wh ** 2 * np.cos(wh * t),
                        -self.heave * wh ** 2 * np.sin(wh * t + 0.5)], axis=1)
        return BaseState(t, self.mat(t), w, self.pos(t), vel, acc, dw)


def _fd(fun, t, h=1e-3):  # noqa: D401
    """4th-order central first derivative of a function of time (arrays)."""
    return (fun(t - 2 * h) - 8 * fun(t - h) + 8 * fun(t + h) - fun(t + 2 * h)) / (12 * h)


@pytest.mark.parametrize("kind", ["ship", "turntable_base"])
def test_base_rates_are_the_derivatives_of_the_attitude(kind):
    base = _Ship([1.0, -2.0, 0.5]) if kind == "ship" else TurntableBase(
        drift=np.array([2.0, -1.0, 0.0]) * units.ARCSEC / 3600, amp=np.array([3.0, 2.0, 1.0]) * units.ARCSEC * 1e4,
        freq=[0.3, 0.7, 1.1], phase=[0.1, 0.2, 0.3])
    t = np.linspace(0.5, 20.0, 7)
    st = base.state(t)
    dmat = _fd(lambda x: base.state(x).mat_nb, t)
    w_num = np.einsum("nji,njk->nik", st.mat_nb, dmat)      # [w x] = mat_bn dmat_nb/dt
    w_num = np.stack([w_num[:, 2, 1], w_num[:, 0, 2], w_num[:, 1, 0]], axis=1)
    assert np.abs(w_num - st.w_nb_b).max() < 1e-9 * np.abs(st.w_nb_b).max()
    dw_num = _fd(lambda x: base.state(x).w_nb_b, t)
    assert np.abs(dw_num - st.dw_nb_b).max() < 1e-8 * np.abs(st.dw_nb_b).max()
    if kind == "ship":
        assert np.allclose(_fd(base.pos, t), st.vel_n, rtol=0, atol=1e-10)
        assert np.allclose(_fd(lambda x: base.state(x).vel_n, t), st.acc_n, rtol=0, atol=1e-10)


def test_general_path_against_an_independent_integration(scenario):
    """Ramped, jerk-limited turns of a non-orthogonal gimbal on a rolling, heaving ship with a
    lever arm: the simulator's increments against solve_ivp of the rate and specific force of
    the independent dense kinematics (:func:`rins_cal.moving_truth.kinematics`, numpy: the
    local level at the IMU centre, Earth rate at its latitude, transport rate, Somigliana
    gravity; itself checked against the navigation equations in tests/test_moored.py) and
    the numpy timeline's gimbal, over samples in a stop, in a phase of a turn and across
    phase boundaries."""
    from rins_cal.moving_truth import kinematics

    sc = scenario.with_(rate_hz=20.0)
    lever = np.array([1.2, -0.7, 2.5])
    ship = _Ship(lever)
    tt = Turntable(accel=4 * DEG, jerk=5 * DEG, nonorthogonality=20 * units.ARCSEC)
    tl = sc.scheme.timeline(120.0, turntable=tt)
    d = simulate(sc, SensorErrors(), duration=120.0, field_n=FIELD, base=ship, timeline=tl)
    site = sc.site

    def mat_ns(t):
        return kinematics(ship, site, t, tl)["mat_ns"]

    def rhs(tau, _y, ta):
        k = kinematics(ship, site, np.array([ta + tau]), tl)
        return np.concatenate([k["w_is_s"][0], k["f_s"][0]])

    seg = d.meta["segments"]
    t_turn = seg["t0"][1]                                   # the first turn starts here
    prof = tl.profiles[tl.profile_index[1]]
    # a stop; the jerk phase at the turn start; across the ends of the first, the fourth and
    # the last phase (where the acceleration or jerk jumps); the stop after the turn
    picks = [int(t_turn * 20) - 5, int(t_turn * 20) + 3] + [int((t_turn + prof.t[i]) * 20) for i in (1, -1)]
    picks += [int((t_turn + prof.duration) * 20) + 2]
    for k in picks:
        ta, tb = k / 20.0, (k + 1) / 20.0
        # over exactly dt from ta (tb - ta of the rounded times is off by up to 1e-13 relative)
        sol = solve_ivp(rhs, (0.0, sc.dt), np.zeros(6), method="DOP853", rtol=1e-13, atol=1e-18, args=(ta,))
        ref = sol.y[:, -1]
        assert np.abs(d.dtheta[k] - ref[:3]).max() < 1e-14, (k, d.dtheta[k] - ref[:3])
        assert np.abs(d.dv[k] - ref[3:]).max() < 1e-15, (k, d.dv[k] - ref[3:])
        # and against 20-point Gauss-Legendre of the same kinematics: the 3-point rule is exact to round-off
        x20, w20 = np.polynomial.legendre.leggauss(20)
        f20 = kinematics(ship, site, ta + (x20 + 1) * sc.dt / 2, tl)["f_s"]
        assert np.abs(d.dv[k] - (f20 * w20[:, None]).sum(0) * sc.dt / 2).max() < 1e-15
        # the attitude at the end of the interval is the exact one
        assert np.abs(quat_to_mat(d.q_ns[k]) - mat_ns(np.array([tb]))[0]).max() < 1e-14


def test_general_path_equals_the_closed_form_on_a_static_base(scenario):
    """A base that does not move, given as a BaseMotion, takes the quadrature path: it must give
    the closed form's increments (to its round-off) and the same labels."""
    class Still:
        lever_b = np.zeros(3)

        def state(self, t):
            n = len(t)
            z = np.zeros((n, 3))
            return BaseState(t, np.broadcast_to(scenario.mat_nb, (n, 3, 3)).copy(), z, z.copy(), z.copy(), z.copy())

    e = scenario.errors.draw(scenario.seed, 0)
    a = simulate(scenario, e, duration=1000.0, field_n=FIELD)
    b = simulate(scenario, e, duration=1000.0, field_n=FIELD, base=Still())
    assert np.abs(a.dtheta - b.dtheta).max() < 1e-16
    assert np.abs(a.dv - b.dv).max() < 5e-12                 # the closed form's own round-off in turns
    assert np.array_equal(a.label, b.label) and np.array_equal(a.turn, b.turn)
    assert np.abs(np.abs(np.sum(a.q_ns * b.q_ns, axis=1)) - 1).max() < 1e-15


def test_turntable_base_wobble_shows_in_the_accelerometers(scenario):
    """A wobble of 2 arcsec at 0.5 Hz about E tilts the IMU: the specific force in the start
    stop swings by g * 2 arcsec about the still base's."""
    amp = 2 * units.ARCSEC
    base = TurntableBase(mat_nb0=scenario.mat_nb, amp=[amp, 0.0, 0.0], freq=[0.5, 0.0, 0.0])
    d = simulate(scenario, SensorErrors(), duration=20.0, field_n=FIELD, base=base)
    z = simulate(scenario, SensorErrors(), duration=20.0, field_n=FIELD)
    dy = (d.dv - z.dv)[:, 1] / d.dt
    assert np.abs(dy).max() == pytest.approx(scenario.site.g * amp, rel=2e-3)
    assert d.meta["base"]["kind"] == "turntable"


# ------------------------------------------------------------------ gimbals and encoders

def test_nonorthogonal_inner_axis_tilts_the_stops(scenario):
    delta = 30 * units.ARCSEC
    d = simulate(scenario, SensorErrors(), duration=400.0, field_n=FIELD,
                 turntable=Turntable(nonorthogonality=delta))
    ideal = simulate(scenario, SensorErrors(), duration=400.0, field_n=FIELD)
    seg = d.meta["segments"]
    kinds = seg["kind"]
    # after the first inner turn of 180 deg the attitude differs from nominal by 2 delta
    inner = [i for i, g in enumerate(seg["gimbal_axis"]) if g == 1][0]
    k = round((seg["t0"][inner + 1] + 5.0) * d.rate_hz)
    assert kinds[inner + 1] == 0
    err = attitude_error(d.q_ns[k], ideal.q_ns[k])
    assert np.linalg.norm(err) == pytest.approx(2 * delta, rel=1e-6)
    assert np.array_equal(d.label, ideal.label)


def test_encoder_channel(scenario):
    res, noise, off = 1e-5, 3e-6, (0.01, -0.02)
    tt = Turntable(encoder=True, encoder_resolution=res, encoder_noise=noise, encoder_offset=off)
    d = simulate(scenario, SensorErrors(), duration=1000.0, field_n=FIELD, turntable=tt)
    exact = simulate(scenario, SensorErrors(), duration=1000.0, field_n=FIELD,
                     turntable=Turntable(encoder=True))
    enc = d.encoder
    assert enc.shape == (d.n, 2)
    q = 2 * math.pi / tt.encoder_counts
    assert abs(q / res - 1) < 1e-6
    assert np.allclose(enc / q, np.round(enc / q), rtol=0, atol=1e-6)
    assert np.all((enc > -math.pi) & (enc <= math.pi + 1e-12))
    # the exact channel is the gimbal angles: the outer turns at 6 deg/s from the start,
    # +-pi after the first 180 deg turns
    assert exact.encoder[0] == pytest.approx([6 * DEG * d.dt, 0.0], abs=1e-15)
    k = round(40 * d.rate_hz)
    assert np.allclose(np.abs(exact.encoder[k]), [math.pi, 0.0], atol=1e-12)
    diff = np.angle(np.exp(1j * (enc - exact.encoder))) - np.array(off)
    # noise plus rounding: sd sqrt(noise^2 + res^2 / 12), mean 0 (4-sigma bounds over 1e5 samples)
    sd = math.sqrt(noise ** 2 + res ** 2 / 12)
    assert np.all(np.abs(diff.std(axis=0) / sd - 1) < 4 * math.sqrt(0.5 / d.n) + 0.01)
    assert np.all(np.abs(diff.mean(axis=0)) < 4 * sd / math.sqrt(d.n) + 1e-9)
    # through a ramped turn the outer encoder follows the true azimuth of the IMU x axis
    rt = simulate(scenario, SensorErrors(), duration=100.0, field_n=FIELD,
                  turntable=Turntable(accel=2 * DEG, encoder=True))
    mats = quat_to_mat(rt.q_ns)
    psi = np.arctan2(mats[:, 1, 0], mats[:, 0, 0])
    assert np.abs(np.angle(np.exp(1j * (psi - rt.encoder[:, 0])))).max() < 1e-9


# ------------------------------------------------------------------ ramped turns on the block Chebyshev path

def test_chebyshev_bound_covers_a_ramp_phase():
    """The a-priori bound with a ramp phase (rins_cal.kinematics.chebyshev_bound, ``ramps``)
    holds for the interpolant it stands for: the components of a vector turned by the phase's
    cubic continued over a block that holds the phase (here cos and sin of theta, the gimbal
    rotation's entries), interpolated at N Chebyshev points, are off by no more than the bound
    minimised over the ellipse, for every degree where the bound is not trivial; without the
    ramp the bound would be broken (so the ramp term is what carries it)."""
    from rins_cal.kinematics import chebyshev_bound

    c = np.array([0.3, 6 * DEG, 0.5 * 3 * DEG, 6 * DEG / 6.0])     # theta0, w0, a0 / 2, J / 6: case (b)'s
    d, half = 0.5, 1.0                     # the jerk phase, and a 2 s block starting 0.5 s before it
    none = np.zeros(0)
    rhos = np.geomspace(1.05, 200.0, 400)
    t = np.linspace(-half, half, 4001)
    x = t + half - 0.5                     # time from the phase start
    theta = c[0] + x * (c[1] + x * (c[2] + x * c[3]))
    checked = broken = 0
    for n in range(2, 30):
        k = np.arange(n + 1)
        tn = -half * np.cos(np.pi * k / n)             # Chebyshev points of the second kind
        xn = tn + half - 0.5
        thn = c[0] + xn * (c[1] + xn * (c[2] + xn * c[3]))
        fit = [np.polynomial.chebyshev.chebfit(tn / half, f(thn), n) for f in (np.cos, np.sin)]
        err = max(np.abs(np.polynomial.chebyshev.chebval(t / half, p) - f(theta)).max()
                  for p, f in zip(fit, (np.cos, np.sin)))
        b = chebyshev_bound(none, none, np.zeros(4, np.int64), np.zeros(3), half, n, rhos,
                            ramps=np.array([[abs(c[1]), abs(c[2]), abs(c[3]), d]])).min()
        b0 = chebyshev_bound(none, none, np.zeros(4, np.int64), np.zeros(3), half, n, rhos).min()
        if 1e-12 < err and b < 1.0:
            checked += 1
            assert err <= b, (n, err, b)
            broken += err > b0
    assert checked >= 5 and broken >= 5


def test_ramped_turns_take_the_block_chebyshev_path(scenario, monkeypatch):
    """Case (b) of bench_simulate (jerk-limited turns, a non-orthogonal inner axis, a wobbling,
    drifting base): the samples inside a phase of a ramp come from the block interpolant, only
    those a boundary cuts (and the last of each profile) from the direct kernel. Against the
    direct kernel everywhere (``method="direct"``): the samples it still computes are
    bit-identical (so the attitude at each profile's end is the commanded one exactly), the
    others' rate integrals agree to 1e-14 of their size plus the time's rounding times the
    angular acceleration, the other integrals to 1e-14 (the turn angle's: the rate times
    ulp(t)), the attitudes to 1e-14."""
    from rins_cal import kinematics
    from rins_cal.kinematics import CHEB_TOL, QuadraturePath
    from rins_cal.simulate import _phase_tables

    tt = Turntable(accel=3 * DEG, jerk=6 * DEG, nonorthogonality=5 * units.ARCSEC)
    base = TurntableBase(mat_nb0=scenario.mat_nb, drift=[0.5 * units.ARCSEC_PER_H, -0.3 * units.ARCSEC_PER_H, 0.0],
                         amp=[1 * units.ARCSEC, 0.7 * units.ARCSEC, 0.2 * units.ARCSEC], freq=[0.2, 0.35, 0.5])
    n = 40000
    tl = scenario.scheme.timeline(n * scenario.dt + 1.0, turntable=tt)
    site, mat_nb = scenario.site, scenario.mat_nb
    g = site.g_n
    vecs = np.stack([mat_nb.T @ site.w_ie_n, -mat_nb.T @ g, mat_nb.T @ FIELD, mat_nb.T @ (g / np.linalg.norm(g))])
    inner = kinematics.quadrature_kernel
    runs = []

    def counted(k, m, *a):
        runs.append((k, m))
        return inner(k, m, *a)

    out = {}
    for method in ("auto", "direct"):
        if method == "auto":
            monkeypatch.setattr(kinematics, "quadrature_kernel", counted)
        qp = QuadraturePath(tl, _phase_tables(tl), base, vecs, mat_nb, np.zeros(3), site, FIELD, scenario.dt, n, 1,
                            method=method)
        out[method] = np.empty((n, 4, 3)), np.empty((n, 4)), np.empty(n, np.int8), np.empty(n, np.int16)
        qp.ideal(0, n, *out[method])
        if method == "auto":
            assert qp.ramps and qp.plan[2] <= CHEB_TOL
        qp.close()
        monkeypatch.undo()
    (a, qa, la, ta), (b, qb, lb, tb) = out["auto"], out["direct"]
    ramped = tl.profile_index >= 0
    n_turns = int(np.sum(ramped & (tl.t0 < n * scenario.dt)))
    n_direct = sum(m for _, m in runs)
    assert 0 < n_direct <= 12 * n_turns + 2 * len(tl.t0)          # the cut samples, not the ramps
    seg = np.searchsorted(tl.t0, np.arange(n) * scenario.dt, side="right") - 1
    assert np.sum(ramped[seg]) > 20 * n_direct                     # the ramps are long
    same = np.zeros(n, bool)
    for k, m in runs:
        same[k:k + m] = True
    assert np.array_equal(a[same], b[same]) and np.array_equal(qa[same], qb[same])
    # every profile's last sample is the direct kernel's
    ends = np.round((tl.t0[ramped] + tl.duration[ramped]) / scenario.dt).astype(int) - 1
    assert np.all(same[ends[ends < n]])
    tol = 1e-14 * np.abs(b[:, 0]).max() + 4 * 3 * DEG * np.spacing(n * scenario.dt) * scenario.dt
    assert np.abs(a[:, 0] - b[:, 0]).max() <= tol
    for v in (1, 2, 3):
        assert np.abs(a[:, v] - b[:, v]).max() <= 1e-14 * np.abs(b[:, v]).max(), v
    assert np.abs(qa - qb).max() < 1e-14
    assert np.array_equal(la, lb) and np.array_equal(ta, tb)
