"""The estimator's closed-form block model against the simulator, and its Jacobians against
numerical derivatives (every custom factor of the graph included)."""
import math

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import A as KA
from gtsam.symbol_shorthand import G as KG
from gtsam.symbol_shorthand import L as KL
from gtsam.symbol_shorthand import R as KR

from rins_cal import units
from rins_cal.fit.estimate import FitOptions, _Problem, site_vectors
from rins_cal.fit.model import CalModel, thermal_integrals
from rins_cal.fit.stats import reduce_dataset
from rins_cal.fit.terms import parse_model
from rins_cal.procedure import load_procedure, simulate_procedure
from rins_cal.rotation import rotvec_to_mat
from rins_cal.scenario import load_scenario
from rins_cal.sensors import SensorErrors, to_vector


def _errors(seed=1):
    rng = np.random.default_rng(seed)
    off = lambda s: (rng.standard_normal((3, 3)) * s) * (1 - np.eye(3))  # noqa: E731
    return SensorErrors(gyro_bias=rng.standard_normal(3) * 0.01 * units.DEG_PER_H,
                        gyro_scale=rng.standard_normal(3) * 1e-5, gyro_misalign=off(5e-5),
                        accel_bias=rng.standard_normal(3) * 50 * units.UG, accel_scale=rng.standard_normal(3) * 1e-5,
                        accel_misalign=off(5e-5), thermal=rng.standard_normal((3, 3)) * 0.01 * units.DEG_PER_H_PER_G,
                        thermal_tau=2.5 * units.HOUR,
                        magnetic=rng.standard_normal((3, 3)) * 0.005 * units.DEG_PER_H_PER_GAUSS)


@pytest.fixture(scope="module")
def tilted():
    """A 0.7 Hz (off-grid segment boundaries) noise-free dataset on a tilted, turned base."""
    sc = load_scenario("jo2023").with_(rate_hz=0.7)
    mat_nb = rotvec_to_mat(np.array([2e-4, -3e-4, 0.01]))
    sc = sc.with_(mat_nb=mat_nb)
    return sc


@pytest.mark.parametrize("name", ["dwell-zyy-coil", "classic-18", "jo2023-16-long"])
def test_block_model_equals_the_simulator(tilted, name):
    proc = load_procedure(name)
    e = _errors()
    d = simulate_procedure(tilted, proc, e)
    st = reduce_dataset(d)
    m = CalModel(st, site_vectors(d.meta))
    th = to_vector(e)
    pg, *_ = m.gyro(th, tilted.mat_nb.T, math.log(e.thermal_tau))
    pa, *_ = m.accel(th, tilted.mat_nb.T)
    # one noise sigma of a 5 min block sum at 0.001 deg/sqrt(h) is 5e-6 rad
    assert np.abs(st.sum_dtheta - pg).max() < 1e-11
    assert np.abs(st.sum_dv - pa).max() < 1e-9 * np.abs(st.sum_dv).max()
    # and a wrong time constant or base attitude is visible at that scale
    pg2, *_ = m.gyro(th, tilted.mat_nb.T, math.log(e.thermal_tau * 1.1))
    assert np.abs(st.sum_dtheta - pg2).max() > 1e-8


def test_thermal_integrals_derivative_is_numerical(tilted):
    d = simulate_procedure(tilted, load_procedure("jo2023-16-long"), SensorErrors())
    m = CalModel(reduce_dataset(d), site_vectors(d.meta))
    tau = 3.0 * units.HOUR
    lam, dlam = thermal_integrals(m, tau)
    h = 1e-5
    lp, _ = thermal_integrals(m, tau * math.exp(h))
    lm, _ = thermal_integrals(m, tau * math.exp(-h))
    num = (lp - lm) / (2 * h)
    assert np.abs(dlam - num).max() < 1e-6 * np.abs(num).max()
    # in a long stop the state relaxes: Int Lambda over a block -> block length x the attitude
    assert np.abs(lam).max() <= m.h.max() + 1e-9


def _problem(sc, proc_name, model, errors, options=None):
    d = simulate_procedure(sc, load_procedure(proc_name), errors)
    st = reduce_dataset(d)
    st.sigma_gyro[:] = 0.001 * units.DEG_PER_SQRT_H * math.sqrt(st.dt)
    st.sigma_accel[:] = 0.003 * units.M_PER_S_PER_SQRT_H * math.sqrt(st.dt)
    return _Problem(CalModel(st, site_vectors(d.meta)), parse_model(model), sc.errors, options or FitOptions(robust=0.0),
                    np.eye(3))


@pytest.mark.parametrize("states", [False, True])
def test_custom_factor_jacobians_are_numerical(tilted, states):
    model = "gyro_bias, gyro_scale:xz, thermal:z, magnetic:full, accel_bias, accel_misalign:yz"
    opts = FitOptions(robust=0.0)
    if states:       # Gauss-Markov biases and base wobble as states of the graph
        opts = FitOptions(robust=0.0, bias_model="gm", gyro_instability=0.002 * units.DEG_PER_H,
                          accel_instability=3 * units.UG, base_wobble=units.ARCSEC, wobble_correlation=600.0)
    pb = _problem(tilted, "dwell-zyy-coil", model, _errors(2), opts)
    rng = np.random.default_rng(3)
    values = gtsam.Values()
    values.insert(KG(0), rng.standard_normal(pb.ng))
    values.insert(KA(0), rng.standard_normal(pb.na))
    values.insert(KR(0), gtsam.Rot3(rotvec_to_mat(np.array([1e-3, -2e-3, 0.02]))))
    values.insert(KL(0), np.array([math.log(2.0 * units.HOUR)]))
    for k in pb.states.keys():
        values.insert(k, rng.standard_normal(3))
    assert bool(pb.states.keys()) == states
    graph = pb.graph()
    # every kind of factor, not every factor: the block factors of each kind of block (a stop,
    # a turn, one straddling a segment boundary; the first and the last) for both sensors, and
    # every factor after the block factors (process chains, priors). All blocks of one kind run
    # the same code; a numerical Jacobian of all of them cost 100 s.
    st = pb.model.stats
    B = pb.model.n_blocks
    kinds = [np.flatnonzero(st.is_stop), np.flatnonzero((st.segments.kind[st.seg] == 1) & st.pure),
             np.flatnonzero(~st.pure)]
    assert all(k.size for k in kinds)
    pick = {0, 1, B - 2, B - 1}
    for k in kinds:
        pick |= set(rng.choice(k, size=min(3, k.size), replace=False).tolist())
    chosen = [f for b in sorted(pick) for f in (2 * b, 2 * b + 1)] + list(range(2 * B, graph.size()))
    for i in chosen:
        f = graph.at(i)
        if not hasattr(f, "whitenedError"):        # the linear process factors: exact by construction
            continue
        keys = list(f.keys())
        lin = f.linearize(values)
        A, b = lin.jacobian()
        col = 0
        for key in keys:
            dim = values.atRot3(key).dim() if key == KR(0) else len(values.atVector(key))
            num = np.zeros((A.shape[0], dim))
            for j in range(dim):
                dx = np.zeros(dim)
                step = 1e-6 if key == KR(0) else 1e-4
                dx[j] = step
                vp, vm = gtsam.Values(values), gtsam.Values(values)
                if key == KR(0):
                    vp.update(key, values.atRot3(key).retract(dx))
                    vm.update(key, values.atRot3(key).retract(-dx))
                else:
                    vp.update(key, values.atVector(key) + dx)
                    vm.update(key, values.atVector(key) - dx)
                num[:, j] = (f.whitenedError(vp) - f.whitenedError(vm)) / (2 * step)
            ana = A[:, col:col + dim]
            scale = max(np.abs(num).max(), 1e-300)
            assert np.abs(ana - num).max() < 1e-6 * scale + 1e-9, (i, gtsam.DefaultKeyFormatter(key))
            col += dim


def test_linear_graph_is_the_linearisation_of_the_nonlinear_graph(tilted):
    pb = _problem(tilted, "jo2023-16-long", "gyro_bias, gyro_scale:xz, thermal:z, accel_bias", _errors(4))
    ell = math.log(3.0 * units.HOUR)
    gfg = pb.linear_graph(ell)
    values = gtsam.Values()
    values.insert(KG(0), np.zeros(pb.ng))
    values.insert(KA(0), np.zeros(pb.na))
    values.insert(KR(0), gtsam.Rot3())
    values.insert(KL(0), np.array([ell]))
    nl = pb.graph().linearize(values)
    # same optimum for the linear variables (the nonlinear graph also frees log T_th)
    va = gfg.optimize()
    pb.thermal = False
    values.erase(KL(0))
    vb = pb.graph().linearize(values).optimize()
    for k in (KG(0), KA(0), KR(0)):
        assert np.allclose(va.at(k), vb.at(k), rtol=1e-8, atol=1e-10)
    assert nl.size() == pb.graph().size()
