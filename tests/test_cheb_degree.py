"""The block Chebyshev path's degree from the run's own functions (rins_cal.kinematics.probe_degree):
the a-priori bound's node count lowered to what the probed Chebyshev coefficients need, never
raised, and still exact to below 2^-53 of the functions' size."""
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rins_cal import kinematics as K
from rins_cal import units
from rins_cal.scenario import load_scenario
from rins_cal.turntable import Turntable, TurntableBase

N_PRIOR = 64


def _points(n):
    """The kernel's Chebyshev points of the second kind on [0, 1] (kinematics._cheb_points)."""
    tau = np.sin(0.5 * np.pi * np.arange(n) / (n - 1)) ** 2
    tau[-1] = 1.0
    return tau


def _values(f, n, probes=1):
    """Probe values (P, n, 16): f in the first column of the rate vector, the other vectors and
    the quaternion constant (their coefficients vanish beyond degree 0)."""
    tau = _points(n)
    v = np.zeros((probes, n, 16))
    v[:, :, 0] = f(tau)
    v[:, :, 3:12] = 1.0
    v[:, :, 12] = 1.0
    return v


def _error(f, n, grid=np.linspace(0.0, 1.0, 2001)):
    tau = _points(n)
    bary = (-1.0) ** np.arange(n)
    bary[0] *= 0.5
    bary[-1] *= 0.5
    return np.abs(K._lagrange_rows(grid, tau, bary) @ f(tau) - f(grid)).max()


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.floats(1e-9, 1.0), st.floats(0.0, 30.0), st.floats(0.0, 2 * math.pi)),
                min_size=1, max_size=5),
       st.floats(0.1, 2.0))
def test_probed_degree_interpolates_to_round_off(waves, offset):
    """For sums of sinusoids (amplitudes 1e-9 to 1, up to 30 rad over the block, a constant
    beside them) the count ``probe_degree`` picks interpolates them to round-off (8e-15 of
    their size on a fine grid: the evaluation's own rounding), is never more than the
    a-priori count it starts from, and at most five more than the least count the exact
    coefficients call for (Jacobi-Anger: ``|a_n| <= 2 A |J_n(w / 2)|`` on the block, the
    interpolant of m points off by at most ``2 sum_{n >= m} |a_n|``, below 2^-53 of the size)."""
    from scipy.special import jv

    def f(t):
        return offset + sum(a * np.cos(w * t + p) for a, w, p in waves)

    size = np.abs(f(np.linspace(0.0, 1.0, 2001))).max()
    n, est = K.probe_degree(_values(f, N_PRIOR), N_PRIOR)
    assert 4 <= n <= N_PRIOR
    assert _error(f, n) <= 8e-15 * size
    deg = np.arange(200)
    coef = sum(2.0 * a * np.abs(jv(deg, 0.5 * w)) for a, w, _ in waves)
    tail = 2.0 * np.cumsum(coef[::-1])[::-1]
    least = int(np.flatnonzero(tail <= K.CHEB_TOL * size)[0])
    assert n <= max(least, 4) + 5, (n, least)
    if n < N_PRIOR:
        assert est <= K.CHEB_TOL


def test_probe_reads_the_values_rounding_as_its_floor():
    """Noise on the values (the time's rounding in a turn angle) raises the floor the
    coefficients are read to: at 1e-12 a smooth function still gets fewer nodes than the
    a-priori count, interpolated to the noise's level; noise far above any rounding (1e-6) or
    values whose coefficients do not fall leave the a-priori count."""
    rng = np.random.default_rng(7)

    def f(t):
        return 1.0 + 0.3 * np.cos(9.0 * t + 0.4)

    v = _values(f, 48)
    v[:, :, 0] += 1e-12 * rng.standard_normal(48)
    n, est = K.probe_degree(v, 48)
    assert n < 48 and est <= K.CHEB_TOL and _error(f, n) <= 8e-15 * 1.3
    v = _values(f, 48)
    v[:, :, 0] += 1e-6 * rng.standard_normal(48)
    assert K.probe_degree(v, 48)[0] == 48 and math.isnan(K.probe_degree(v, 48)[1])
    v = _values(lambda t: np.cos(200.0 * t), 32)
    assert K.probe_degree(v, 32)[0] == 32


def _ideal(sc, tl, base, k0, m, method, lever=np.zeros(3)):
    from rins_cal.kinematics import QuadraturePath
    from rins_cal.simulate import _phase_tables

    site, field, mat_nb = sc.site, np.array([2e-5, 3e-5, -4e-5]), sc.mat_nb
    g = site.g_n
    vecs = np.stack([mat_nb.T @ site.w_ie_n, -mat_nb.T @ g, mat_nb.T @ field, mat_nb.T @ (g / np.linalg.norm(g))])
    qp = QuadraturePath(tl, _phase_tables(tl), base, vecs, mat_nb, lever, site, field, sc.dt, m, 1, method=method)
    out = np.empty((m, 4, 3)), np.empty((m, 4)), np.empty(m, np.int8), np.empty(m, np.int16)
    qp.ideal(k0, m, *out)
    prior = None
    if method == "auto":
        amp, omega, start, drift = qp.ch_args[:4]
        const = (qp.kinds != 0) & (qp.tabs[0] < 0)
        rate = float(np.max(np.abs(tl.rate[const]))) if np.any(const) else 0.0
        ramps = K._ramp_rows(qp.kinds, qp.tabs) if qp.ramps else None
        prior = K.chebyshev_plan(amp, omega, start, drift, sc.dt, rate, float(np.mean(tl.duration)) / sc.dt,
                                 ramps=ramps)
    qp.close()
    return qp.plan, prior, out


def test_probed_plan_is_cheaper_and_exact_late_in_a_long_run():
    """A wobbling, drifting turntable base under ramped turns (bench_simulate's case (b)) over a
    100 h timeline: the probed plan has fewer nodes a sample than the a-priori one (the
    bound's Bernstein-ellipse maximum is pessimistic by several degrees), and 99 h into the
    run, where the time's rounding is largest, the interpolant still agrees with the direct
    kernel: the stops' integrals to 2e-15 of their size and attitudes to 1e-14, the turns'
    attitudes to the time's rounding (ulp(t) x rate, both paths alike)."""
    sc = load_scenario("jo2023")
    tt = Turntable(accel=3 * units.DEG, jerk=6 * units.DEG, nonorthogonality=5 * units.ARCSEC)
    base = TurntableBase(mat_nb0=sc.mat_nb, drift=[0.5 * units.ARCSEC_PER_H, -0.3 * units.ARCSEC_PER_H, 0.0],
                         amp=[1 * units.ARCSEC, 0.7 * units.ARCSEC, 0.2 * units.ARCSEC], freq=[0.2, 0.35, 0.5])
    tl = sc.scheme.timeline(100 * 3600.0, turntable=tt)
    k0, m = int(99 * 3600 / sc.dt), 6000
    plan, prior, a = _ideal(sc, tl, base, k0, m, "auto")
    _, _, b = _ideal(sc, tl, base, k0, m, "direct")
    assert plan is not None and prior is not None and plan[2] <= K.CHEB_TOL
    assert plan[1] / plan[0] < prior[1] / prior[0] and plan[1] <= prior[1] * plan[0] / prior[0] + 1
    stop = (tl.kind == 0)[np.searchsorted(tl.t0, (k0 + np.arange(m)) * sc.dt, side="right") - 1]
    assert stop.sum() > 1000
    for v in range(4):
        scale = np.abs(b[0][:, v]).max()
        d = np.abs(a[0][:, v] - b[0][:, v]).max(axis=1)
        assert d[stop].max() <= 2e-15 * scale, (v, d[stop].max() / scale)
    dq = np.abs(a[1] - b[1]).max(axis=1)
    assert dq[stop].max() < 1e-14
    # in the turns both paths carry the time's rounding into the turn angle: ulp(t) x rate
    assert dq.max() < 1e-14 + 4 * np.spacing((k0 + m) * sc.dt) * np.abs(tl.rate).max()


@pytest.mark.parametrize("name", ["moored-5deg-8s", "sea-state-4"])
def test_probed_plan_of_the_moored_presets(name):
    """The moored presets' probed plans: never more nodes than the a-priori plan of the same
    block, the estimate below 2^-53 (their agreement with the direct kernel:
    tests/test_moored.py::test_block_chebyshev_equals_the_direct_kernel)."""
    from rins_cal.moored import load_motion

    sc = load_scenario("jo2023")
    mot = load_motion(name).with_mean(sc.mat_nb)
    tl = sc.scheme.timeline(2 * 3600.0)
    plan, prior, _ = _ideal(sc, tl, mot, 0, 2000, "auto", lever=mot.lever_b)
    assert plan is not None and prior is not None and plan[2] <= K.CHEB_TOL
    assert plan[1] / plan[0] <= prior[1] / prior[0]
