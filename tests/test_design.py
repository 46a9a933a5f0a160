import itertools
import math

import numpy as np
import pytest

from rins_cal import units
from rins_cal.cli import main
from rins_cal.fit import design as D
from rins_cal.procedure import Move, Procedure, Stop, load_procedure

# a short mission keeps the budget engine's moment matrix quick to build in the default suite
MISSION_H = 10.0


def _small(estimate="gyro_bias, gyro_scale:z, thermal:cathode:yz, accel_bias"):
    r = 6 * units.DEG
    steps = (Stop(3600.0), Move("E", math.pi, r), Stop(3600.0), Move("U", math.pi, r), Stop(3600.0),
             Move("E", -math.pi / 2, r), Stop(3600.0))
    return Procedure("small", steps, estimate=estimate)


def test_information_matches_the_fit_block_model():
    """The CasADi information (continuous-time stops, three-block turns) against the
    information of the fit's own block model on a noise-free simulation."""
    p = _small("gyro_bias, gyro_scale:z, gyro_misalign:z, thermal:cathode:yz, magnetic:per-axis, accel_bias")
    dz = D.Design(p.estimate)
    mine = dz.info(D.structure_of(p))
    ref = D.bound_from_blocks(p, p.estimate) + np.diag(dz.prior_diag)
    s1 = np.sqrt(np.diag(np.linalg.inv(mine)))
    s2 = np.sqrt(np.diag(np.linalg.inv(ref)))
    c = dz.coords
    est = list(c.est) + [c.ell]
    assert np.allclose(s1[est], s2[est], rtol=2e-2)
    # and not trivially: T_th and the thermal gradient are determined from the transients
    assert s1[c.ell] < 1.0


def test_closed_form_stop_integrals():
    tau, d = 3.0, 2.0
    t = np.linspace(0, d, 400001)
    e = np.exp(-t / tau)
    E = math.exp(-d / tau)
    x = d / tau
    assert np.trapezoid(t * e, t) == pytest.approx(tau ** 2 * (1 - E * (1 + x)), rel=1e-8)
    assert np.trapezoid(t * e * e, t) == pytest.approx((tau / 2) ** 2 * (1 - E * E * (1 + 2 * x)), rel=1e-8)
    assert np.trapezoid(t * t * e * e, t) == pytest.approx(2 * (tau / 2) ** 3 * (1 - E * E * (1 + 2 * x + 2 * x * x)),
                                                           rel=1e-8)


def test_casadi_gradient_and_hessian_against_finite_differences():
    import casadi as ca
    p = _small()
    dz = D.Design(p.estimate)
    cr = D.make_criterion(dz, "A")
    st = D.structure_of(p)
    xm = ca.MX.sym("x", st.n_stops + 3)
    coils = [ca.DM.zeros(3)] * (st.n_stops - 1) + [xm[st.n_stops:] * units.GAUSS]
    info = dz.to_coords_mx(dz.info_mx(st, [xm[k] for k in range(st.n_stops)], coils))
    f = cr.c0 + ca.trace(ca.solve(info, ca.DM(cr.W)))
    F = ca.Function("f", [xm], [f, ca.gradient(f, xm), ca.hessian(f, xm)[0]])
    x0 = np.array([2000.0, 3000.0, 4000.0, 5000.0, 0.5, -1.0, 2.0])

    def num(xx):
        cl = st.coils.copy()
        cl[-1] = xx[st.n_stops:] * units.GAUSS
        return cr.value(np.linalg.inv(dz.info(st, xx[:st.n_stops], cl)))

    f0, g, H = (np.asarray(v).squeeze() for v in F(x0))
    assert f0 == pytest.approx(num(x0), rel=1e-8)
    for k in range(len(x0)):
        h = 1e-3 * (abs(x0[k]) if k < st.n_stops else 1.0)
        e = np.zeros(len(x0))
        e[k] = h
        fd = (num(x0 + e) - num(x0 - e)) / (2 * h)
        assert g[k] == pytest.approx(fd, rel=1e-4, abs=1e-6 * abs(g).max())
        gp = np.asarray(F(x0 + e)[1]).ravel()
        gm = np.asarray(F(x0 - e)[1]).ravel()
        assert np.allclose(H[k], (gp - gm) / (2 * h), rtol=1e-3, atol=1e-5 * np.abs(H).max())
    assert abs(g[-3:]).max() > 0          # the coil field of the last stop matters


def test_optimised_durations_lower_the_criterion_for_the_same_total_time(tmp_path):
    p = _small()
    assert D.stop_groups(p).tolist() == [0, 1, 1, 2]
    res = D.optimise_durations(p, p.estimate, kind="A", group="stop", max_iter=40)
    assert res.after < 0.95 * res.before
    assert res.procedure.duration == pytest.approx(p.duration, abs=0.01)
    assert np.all(res.durations >= 600 - 1e-3)
    # the written procedure reads back with the same attitudes, durations and criterion
    f = tmp_path / "d.toml"
    f.write_text(D.procedure_toml(res.procedure))
    back = load_procedure(f)
    assert np.allclose([s.duration for s in back.steps], [s.duration for s in res.procedure.steps], atol=1e-3)
    for a, b in zip(back.attitudes(), res.procedure.attitudes()):
        assert np.allclose(a, b)
    dz = D.Design(p.estimate)
    assert res.criterion.value(np.linalg.inv(dz.info(D.structure_of(back)))) == pytest.approx(res.after, rel=1e-5)
    text = D.step_list(back)
    assert "turn E +180 deg" in text and "total" in text


def test_mission_criterion_is_the_budget_of_the_residual_covariance():
    """c0 + trace(W P) equals trace(M R) with R formed as Calibration.residual_covariance
    does, for the design's posterior."""
    from rins_cal.sensors import PARAM_BLOCKS, prior_covariance
    p = _small()
    dz = D.Design(p.estimate)
    cr = D.make_criterion(dz, "mission", hours=MISSION_H)
    P = np.linalg.inv(dz.info(D.structure_of(p)))
    c = dz.coords
    T45 = c.T[:45]
    E, N = T45[:, c.est], T45[:, c.nui]
    P_ee, P_ec = P[np.ix_(c.est, c.est)], P[np.ix_(c.est, c.nui)]
    L = -P_ec
    noise = P_ee - L @ L.T
    K = N - E @ L
    R = K @ K.T + E @ noise @ E.T
    mm = D.mission_moments(dz.scenario, None, MISSION_H)
    tb = PARAM_BLOCKS["thermal"]
    expect = np.sum(mm.M * R) + mm.white + P[c.ell, c.ell] * np.sum(mm.M_ell * prior_covariance(dz.table)[tb, tb])
    assert cr.value(P) == pytest.approx(expect, rel=1e-9)
    # the residual of the uncompensated prior is larger
    assert np.sum(mm.M * prior_covariance(dz.table)) > np.sum(mm.M * R)


def test_sequence_search_finds_the_brute_force_optimum_on_a_small_case():
    model = "gyro_bias, gyro_scale, thermal:cathode:yz, accel_bias"
    cands = D.reachable_attitudes("gimbal")
    assert len(cands) == 16 and len(D.reachable_attitudes("turntable")) == 24
    cands = cands[::2]                      # eight of them: 64 sequences to enumerate
    res = D.design_sequence(model, fixture="gimbal", total_hours=3.0, n_stops=3, kind="A", polish=False,
                            attitudes=cands)
    dz, cr = res.design, res.criterion
    best = None
    cache = {}
    start = np.eye(3)
    for a, b in itertools.product(range(len(cands)), repeat=2):
        seq = [(start, np.zeros(3)), (cands[a], np.zeros(3)), (cands[b], np.zeros(3))]
        p = D.sequence_procedure("b", "gimbal", start, [(m, c, 1.0) for m, c in seq], 6 * units.DEG, model, cache)
        tt = D.structure_of(p).turn_time
        p = D.with_durations(p, np.full(3, (3 * units.HOUR - tt) / 3))
        v = cr.value(np.linalg.inv(dz.info(D.structure_of(p))))
        best = v if best is None else min(best, v)
    assert res.before <= best * (1 + 1e-9)


def test_cli_design_prints_the_bound_and_refuses_bad_input(capsys, tmp_path):
    assert main(["design", "jo2023-16-long", "--criterion", "A"]) == 0
    out = capsys.readouterr().out
    assert "jo2023-16-long" in out and "bias sig" in out and "nan" not in out
    line = [ln for ln in out.splitlines() if ln.startswith("jo2023-16-long")][0]
    assert " - " in line                       # thermal.xy is not estimated by this procedure
    assert main(["design", "jo2023-16-long", "--hours", "-1"]) == 2
    assert main(["design", "jo2023-16-long", "--min-stop", "0", "--optimise"]) == 2
    capsys.readouterr()
    assert main(["design", "jo2023-16-long", "--terms", "bogus", "--criterion", "A"]) == 2
    err = capsys.readouterr().err
    assert "bogus" in err and "gyro_bias" in err and "hours" not in err.split("bogus")[0]
    assert main(["design", "jo2023-16-long", "--optimise", "--hours", "1"]) == 2
    assert main(["design", "jo2023-16-long", "--alignment", "0"]) == 2
    assert main(["design", "jo2023-16-long", "--alignment", "1", "--criterion", "A"]) == 2
    assert "mission criterion" in capsys.readouterr().err
    assert main(["design", "--sequence", "--coil-max", "0"]) == 2
    assert main(["design", "--sequence", "--attitudes", "N E -U; U N -E", "--hours", "4"]) == 2
    assert "cannot reach" in capsys.readouterr().err
    from importlib.resources import files
    text = (files("rins_cal.presets.schemes") / "single-axis-4.toml").read_text()
    open_scheme = tmp_path / "open.toml"
    open_scheme.write_text(text.replace("closed = true", "closed = false"))
    assert main(["design", "jo2023-16-long", "--scheme", str(open_scheme)]) == 2
    assert "not closed" in capsys.readouterr().err
    out_file = tmp_path / "d.toml"
    assert main(["design", "jo2023-16-long", "--criterion", "A", "--optimise", "--group", "all", "--steps",
                 "-o", str(out_file)]) == 0
    out = capsys.readouterr().out
    assert "cumulative" not in out and "total 11.47 h" in out
    assert load_procedure(out_file).n_stops == 17


def test_alignment_map_balances_the_error_equations_of_the_budget_engine():
    """The initial attitude the alignment leaves (alignment_map) cancels, at the start of a
    static mission without rotation, the attitude rate and the velocity error that each
    residual bias drives in the budget engine: the equations the alignment balances."""
    from rins_cal.linear import LinearEngine
    from rins_cal.scenario import load_scenario
    from rins_cal.sensors import PARAM_BLOCKS
    sc = load_scenario("jo2023")
    A = D.alignment_map(sc, "none")
    eng = LinearEngine(sc, scheme="none", duration=20 * units.MINUTE, output_step=60.0)
    S = eng.sensitivity(sc.errors.thermal_tau).state           # (m, 7, 45)
    ia = PARAM_BLOCKS["init_att"]
    k10 = int(np.argmin(abs(eng.t - 10 * units.MINUTE)))
    checks = [(PARAM_BLOCKS["accel_bias"].start + i, slice(3, 5)) for i in range(2)]
    checks += [(PARAM_BLOCKS["gyro_bias"].start + i, slice(0, 1)) for i in range(3)
               if abs(A[2, PARAM_BLOCKS["gyro_bias"].start + i]) > 0]       # the east gyro: phi_E
    assert len(checks) == 3
    for k, rows in checks:
        alone = S[k10, rows, k]
        aligned = alone + S[k10, rows][:, ia] @ A[:, k]
        assert np.linalg.norm(aligned) < 0.02 * np.linalg.norm(alone), (k, alone, aligned)


def test_after_alignment_criterion_is_the_budget_engine_after_alignment():
    """For a fixed design, the criterion with the alignment is the budget's exact
    covariance 'all' row after calibration and alignment (rins_cal.budget.run_budget with
    the residual covariance J R J^T + N_align as its after-covariance), plus the T_th term
    the 45-parameter budget does not carry."""
    from rins_cal.budget import run_budget
    from rins_cal.sensors import PARAM_BLOCKS
    p = _small()
    dz = D.Design(p.estimate)
    cr = D.make_criterion(dz, "mission", hours=MISSION_H, alignment_hours=1.0)
    cr0 = D.make_criterion(dz, "mission", hours=MISSION_H)
    P = np.linalg.inv(dz.info(D.structure_of(p)))
    c = dz.coords
    T45 = c.T[:45]
    E, N = T45[:, c.est], T45[:, c.nui]
    L = -P[np.ix_(c.est, c.nui)]
    K = N - E @ L
    R = K @ K.T + E @ (P[np.ix_(c.est, c.est)] - L @ L.T) @ E.T
    ia = PARAM_BLOCKS["init_att"]
    J = np.eye(45)
    J[ia, :] = D.alignment_map(dz.scenario)
    R_al = J @ R @ J.T
    R_al[ia, ia] += D.alignment_noise(dz.scenario, 1.0)
    sc = dz.scenario.with_(duration=MISSION_H * units.HOUR)
    b = run_budget(sc, sources=["all"], runs=2, after_cov=R_al)
    tau_term = cr.W[c.ell, c.ell] * P[c.ell, c.ell]
    assert cr.value(P) - tau_term == pytest.approx(b.row("all", "after").trms_cov ** 2, rel=2e-3)
    # the alignment changes the figure (heading from the residual east gyro bias and noise)
    assert cr.value(P) != pytest.approx(cr0.value(P), rel=1e-4)
    assert "alignment" in cr.label
