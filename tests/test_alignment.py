"""Alignment: conventions, coarse alignment, strapdown, discretisation, filter health, CLI."""
import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
from scipy.linalg import expm

from alignment import FilterModel, align, coarse_align, hpr_covariance, hpr_from_mat, mat_from_hpr, phi_between
from alignment.analytic import static_limits
from alignment.gimbal import rate_jumps, site_from_meta, timeline_from_meta
from alignment.model import Discretiser, coupling, discretise, nav_matrix
from alignment.state import read_aligned_state
from alignment.strapdown import strapdown_block
from alignment.study import study_scenario
from rins_cal import units
from rins_cal.cli import main
from rins_cal.config import InputError
from rins_cal.dataset import write_dataset
from rins_cal.earth import RATE, principal_radii
from rins_cal.rotation import axis_rotation, quat_to_mat, rotvec_to_mat
from rins_cal.scheme import load_scheme
from rins_cal.sensors import SensorErrors
from rins_cal.simulate import simulate

DRIFT = 0.01 * units.DEG_PER_H


@pytest.fixture(scope="module")
def jo(scenario):
    """The paper's scenario (conftest); ``field`` is its IGRF field (conftest)."""
    return scenario


def _sc(jo, scheme="jo2023-16", rate=10.0, **kw):
    return jo.with_(scheme=load_scheme(scheme), rate_hz=rate, **kw)


# ------------------------------------------------------------------ conventions
@pytest.mark.parametrize("hpr", [(0.0, 0.0, 0.0), (0.5, 0.1, -0.2), (3.0, -0.3, 0.4), (5.9, 0.0, 1.0)])
def test_hpr_round_trip(hpr):
    m = mat_from_hpr(hpr)
    assert np.allclose(m @ m.T, np.eye(3), atol=1e-14)
    assert np.allclose(hpr_from_mat(m), hpr, atol=1e-12)


def test_heading_matches_scenario_vehicle_heading():
    # rins_cal.scenario builds mat_nb for vehicle_heading h; its forward axis y_b points at h from north
    h = math.radians(30.0)
    mat_nb = np.array([[math.cos(h), math.sin(h), 0.0], [-math.sin(h), math.cos(h), 0.0], [0.0, 0.0, 1.0]])
    assert hpr_from_mat(mat_nb) == pytest.approx([h, 0.0, 0.0], abs=1e-14)
    # nose up gives positive pitch, right side down positive roll
    assert hpr_from_mat(mat_from_hpr([0.0, 0.1, 0.0]) )[1] == pytest.approx(0.1)
    right_down = mat_from_hpr([0.0, 0.0, 0.1])
    assert right_down[2, 0] < 0  # the right axis x_b points below the horizon


def test_phi_and_hpr_covariance_signs():
    c = mat_from_hpr([0.7, 0.05, -0.02])
    phi = np.array([1e-4, -2e-4, 3e-4])
    computed = rotvec_to_mat(-phi) @ c
    assert np.allclose(phi_between(computed, c), phi, rtol=1e-8, atol=1e-16)
    # level vehicle: a heading error phi_U shows as heading error +phi_U, sigma_heading = sigma_phi_U
    lev = mat_from_hpr([0.7, 0.0, 0.0])
    d = hpr_from_mat(rotvec_to_mat(-np.array([0, 0, 1e-5])) @ lev) - hpr_from_mat(lev)
    assert d[0] == pytest.approx(1e-5, rel=1e-5)
    cov = hpr_covariance(lev, np.diag([1.0, 4.0, 9.0]) * 1e-10)
    assert math.sqrt(cov[0, 0]) == pytest.approx(3e-5, rel=1e-6)


def test_static_limits_formula():
    lat, g = math.radians(36.35), 9.8
    lim = static_limits([DRIFT, 0, 0], [1e-4, 2e-4, 0], lat, g)
    assert lim == pytest.approx([-2e-4 / g, 1e-4 / g, -DRIFT / (RATE * math.cos(lat)) + math.tan(lat) * 1e-4 / g])


# ------------------------------------------------------------------ coarse
def test_coarse_alignment_exact_without_errors_while_turning(jo, field):
    h = math.radians(-57.0)
    mat_nb = np.array([[math.cos(h), math.sin(h), 0.0], [-math.sin(h), math.cos(h), 0.0], [0.0, 0.0, 1.0]])
    sc = _sc(jo, "jo2023-16", rate=20.0, mat_nb=mat_nb)
    d = simulate(sc, SensorErrors(), duration=200.0, field_n=field)
    tl, site = timeline_from_meta(d.meta), site_from_meta(d.meta)
    c = coarse_align(d, tl, site, duration=150.0)     # a U turn, an E turn and stops
    # each turning increment is rotated with the mid-interval gimbal attitude: second order in
    # the 0.3 deg a sample turns, 2e-7 rad here, against the ~1 mrad a 0.01 deg/h drift causes
    assert np.abs(phi_between(c.mat_nb, mat_nb)).max() < 1e-6
    assert c.hpr[0] == pytest.approx(h % (2 * math.pi), abs=1e-6)


def test_coarse_heading_error_is_the_gyrocompass_error(jo, field):
    e = SensorErrors(gyro_bias=np.array([DRIFT, 0.0, 0.0]))
    d = simulate(_sc(jo, "none"), e, duration=120.0, field_n=field)
    c = coarse_align(d, timeline_from_meta(d.meta), site_from_meta(d.meta), 120.0)
    phi = phi_between(c.mat_nb, np.eye(3))
    assert phi[2] == pytest.approx(-DRIFT / (RATE * math.cos(jo.site.lat)), rel=1e-3)


def test_coarse_refuses_moving_data(jo, field):
    d = simulate(_sc(jo, "none"), SensorErrors(), duration=60.0, field_n=field)
    d.dv[:] *= 1.2
    with pytest.raises(InputError, match="not static"):
        coarse_align(d, timeline_from_meta(d.meta), site_from_meta(d.meta), 60.0)


# ------------------------------------------------------------------ strapdown
def _free_run(d, use_jumps=True):
    site = site_from_meta(d.meta)
    jump = rate_jumps(timeline_from_meta(d.meta), d.n, d.rate_hz)
    if not use_jumps:
        jump[:] = 0
    q, v, prev = d.q_ns0.copy(), np.zeros(3), np.zeros(6)
    s0, s1 = np.empty((3, 3)), np.empty((3, 3))
    rn, re = principal_radii(site.lat, site.alt)
    gg, ga = np.empty((2, 3, 3, 3)), np.empty((2, 3, 3, 3))
    strapdown_block(d.dtheta, d.dv, jump, 0, d.n, d.dt, q, v, prev, np.zeros(3), np.zeros(3), np.eye(3),
                    np.eye(3), site.w_ie_n, site.g_n, 1 / rn, 1 / re, math.tan(site.lat), s0, s1, gg, ga, np.zeros(3))
    return phi_between(quat_to_mat(q), quat_to_mat(d.q_ns[-1])), v


def test_strapdown_error_free_while_turning(jo, field):
    d = simulate(_sc(jo, "jo2023-16", 10.0), SensorErrors(), duration=3600.0, field_n=field)
    phi, v = _free_run(d)
    assert np.abs(phi).max() < 1e-8          # rad over 1 h of turns at 10 Hz
    assert np.abs(v[:2]).max() < 1e-4        # m/s (a 1e-7 rad tilt gives 3.5e-3 m/s in an hour)
    # the two-sample corrections across a rate jump book r h^2 (f x a) / 12 for the whole turn
    phi_bad, v_bad = _free_run(simulate(_sc(jo, "jo2023-16", 10.0), SensorErrors(), duration=70.0, field_n=field),
                               use_jumps=False)
    assert np.abs(v_bad).max() > 5e-4


# ------------------------------------------------------------------ discretisation
def test_discretiser_equals_direct_van_loan_in_a_stop(jo):
    a = nav_matrix(jo.site)
    qc = np.array([3e-7 ** 2] * 3 + [1e-4 ** 2] * 3 + [1e-12] * 3 + [1e-9] * 3)
    T = 30.0
    c = mat_from_hpr([0.3, 0.2, 2.9])                       # an arbitrary IMU attitude, standing still
    b0, b1 = coupling(FilterModel(1e-8, 1e-4, 0, 0), c * T, c * T * T / 2)
    phi_a, qd_a = Discretiser(a, qc)(b0, b1, T)
    phi_b, qd_b = discretise(a, b0, b1, T, qc)
    assert np.allclose(phi_a, phi_b, rtol=1e-10, atol=1e-14)
    assert np.allclose(qd_a, qd_b, rtol=1e-8, atol=1e-12 * np.abs(qd_b).max())


@pytest.mark.parametrize("bias_rw, q_tol", [(0.0, 1e-3), (1.0, 0.1)])
def test_discretiser_matches_fine_steps_while_turning(jo, bias_rw, q_tol):
    """A 10 s block inside a 6 deg/s turn (60 deg): Phi and Qd against the product of 500
    exact sub-step exponentials of the time-varying F(t) (and the recursion of Qd). Without a
    bias random walk (the default model) Qd is exact; with one (here an absurdly large one, so
    that it dominates) its turn terms are kept to leading order."""
    a = nav_matrix(jo.site)
    qc = np.array([3e-7 ** 2] * 3 + [1e-4 ** 2] * 3 + [1e-12 * bias_rw] * 3 + [1e-9 * bias_rw] * 3)
    T, n = 10.0, 500
    h = T / n
    tau = (np.arange(n) + 0.5) * h
    c = axis_rotation(np.array([0.6, 0.0, 0.8]), 0.1047 * tau)
    s0 = c.sum(axis=0) * h
    s1 = np.einsum("k,kij->ij", T - tau, c) * h
    phi_a, qd_a = Discretiser(a, qc)(*coupling(FilterModel(1e-8, 1e-4, 0, 0), s0, s1), T)
    phi_ref, qd_ref = np.eye(12), np.zeros((12, 12))
    for k in range(n):
        f = np.zeros((12, 12))
        f[0:6, 0:6] = a
        f[0:3, 6:9] = -c[k]
        f[3:6, 9:12] = c[k]
        e = expm(f * h)
        phi_ref = e @ phi_ref
        qd_ref = e @ qd_ref @ e.T + np.diag(qc) * h
    # the direct couplings (phi to gyro bias, dv to accelerometer bias) to 1e-5; every coupling of
    # phi and of dv to 1e-4 of the largest of its rows (what is left is the A^2 term of the turn)
    for r, c_ in ((slice(0, 3), slice(6, 9)), (slice(3, 6), slice(9, 12))):
        assert np.abs(phi_a[r, c_] - phi_ref[r, c_]).max() <= 1e-5 * np.abs(phi_ref[r, c_]).max()
    for r in (slice(0, 3), slice(3, 6)):
        ref = phi_ref[r, 6:12]
        assert np.abs(phi_a[r, 6:12] - ref).max() <= 1e-4 * np.abs(ref).max()
    assert np.allclose(phi_a[0:6, 0:6], phi_ref[0:6, 0:6], atol=1e-12)
    d = np.sqrt(np.outer(np.diag(qd_ref), np.diag(qd_ref)))
    d[d == 0] = 1.0
    assert np.abs((qd_a - qd_ref) / d).max() < q_tol


def test_filterpy_behind_one_adapter():
    root = Path(__file__).resolve().parents[1]
    users = [p.relative_to(root).as_posix() for p in list((root / "alignment").rglob("*.py"))
             + list((root / "rins_cal").rglob("*.py")) if re.search(r"^\s*(from|import) filterpy", p.read_text(), re.M)]
    assert users == ["alignment/kalman.py"]


# ------------------------------------------------------------------ the filter
def test_error_free_alignment_converges(jo, field):
    d = simulate(_sc(jo, "jo2023-16"), SensorErrors(), duration=1800.0, field_n=field)
    r = align(d, FilterModel.from_table(jo.errors), block=10.0)
    phi = r.phi_errors(d)
    assert np.abs(phi[-1]).max() < 2e-6
    assert np.allclose(r.mat_nb, np.eye(3), atol=2e-6)


def test_innovations_standardised_and_covariance_pd_24h(field):
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    d = simulate(sc, run=1, duration=24 * 3600.0, field_n=field)
    r = align(d, FilterModel.from_table(sc.errors), block=30.0)
    y = r.innovation
    assert np.all(np.abs(y.mean(axis=0)) < 0.1)
    assert np.all(np.abs(y.var(axis=0) - 1.0) < 0.15)
    assert np.nanmin(r.min_eig) > 0 and np.isfinite(r.min_eig).sum() >= len(r.min_eig) // 60
    p = r.P / np.sqrt(np.outer(np.diag(r.P), np.diag(r.P)))
    assert np.array_equal(r.P, r.P.T)
    assert np.linalg.eigvalsh(p).min() > 1e-12
    assert np.all(np.isfinite(r.sigma))
    # heading: ARW / (W cos L sqrt T) early, then the floor where the heading's own random walk
    # (vertical gyro noise) balances the gyrocompass: ARW / sqrt(W cos L)
    from alignment.analytic import heading_noise_floor, heading_noise_limit
    i1 = np.searchsorted(r.time, 3600.0)
    assert r.sigma[i1, 2] == pytest.approx(heading_noise_limit(sc.errors.gyro_arw, sc.site.lat, 3600.0), rel=0.05)
    assert r.sigma[-1, 2] == pytest.approx(heading_noise_floor(sc.errors.gyro_arw, sc.site.lat), rel=0.05)


def test_covariance_pd_24h_without_rotation(field):
    sc = study_scenario("none", rate_hz=10.0)
    d = simulate(sc, run=2, duration=24 * 3600.0, field_n=field)
    r = align(d, FilterModel.from_table(sc.errors), block=60.0)
    assert np.nanmin(r.min_eig) > 0 and np.isfinite(r.min_eig).sum() >= len(r.min_eig) // 60
    assert np.array_equal(r.P, r.P.T)
    # the unobservable heading keeps its static limit for a day
    assert r.sigma[-1, 2] == pytest.approx(0.8417 * units.MIL, rel=0.02)


def test_bad_filter_inputs(jo, field):
    d = simulate(_sc(jo, "none"), SensorErrors(), duration=30.0, field_n=field)
    m = FilterModel.from_table(jo.errors)
    with pytest.raises(InputError, match="longer than the data"):
        align(d, m, duration=60.0)
    with pytest.raises(InputError, match="shorter than one filter block"):
        align(d, m, block=60.0)
    with pytest.raises(ValueError, match="init_heading"):
        FilterModel(1e-8, 1e-4, 0, 0, init_heading=0.0)
    d.meta.pop("segments")
    with pytest.raises(InputError, match="segment table"):
        align(d, m)


# ------------------------------------------------------------------ CLI and the aligned state
@pytest.fixture(scope="module")
def dataset(tmp_path_factory, field):
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    d = simulate(sc, run=3, duration=1800.0, field_n=field)
    return write_dataset(tmp_path_factory.mktemp("al") / "d.npz", d), d


def test_cli_align_table_json_and_state(dataset, tmp_path, capsys):
    path, d = dataset
    out = tmp_path / "state.json"
    noise = ["--accel-vrw", "10 ug/sqrt(Hz)"]       # the dataset's accelerometer noise (jo2023 has none)
    assert main(["align", str(path), "--duration", "20 min", "--block", "10 s", "-o", str(out)] + noise) == 0
    text = capsys.readouterr().out
    assert "heading" in text and "error [mil]" in text and "wrote" in text
    assert "30 states" in text            # auto: the IMU turns and jo2023 has scale factors/misalignments
    assert main(["align", str(path), "--duration", "20min", "--block", "10 s", "--json", "--model", "bias"]
                + noise) == 0
    js = json.loads(capsys.readouterr().out)
    assert js["alignment_time_s"] == pytest.approx(1200.0)
    att = js["attitude"]
    for k in ("heading", "pitch", "roll"):
        assert abs(att[k]["error_rad"]) < 4 * att[k]["sigma_rad"] + 1e-7
    st = read_aligned_state(out)
    assert st.time == pytest.approx(1200.0)
    assert np.allclose(st.q_ns, js["q_ns"], atol=1e-5)
    assert st.P.shape == (30, 30) and len(st.state_names) == 30 and len(js["states"]) == 12
    # no overwrite without --force; with it, fine
    assert main(["align", str(path), "--block", "10 s", "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert main(["align", str(path), "--duration", "20 min", "--block", "10 s", "-o", str(out), "--force"]) == 0


def test_aligned_state_starts_navigation(dataset, tmp_path, capsys):
    from alignment.state import aligned_state
    from rins_cal.navigate import navigate

    path, d = dataset
    sc = study_scenario("jo2023-16", rate_hz=10.0)
    r = align(d, FilterModel.from_table(sc.errors), duration=1200.0, block=10.0)
    st = aligned_state(r)
    nav = navigate(d, st.to_nav_state(), output_step=10.0)
    assert nav.time[0] == pytest.approx(1200.0)
    assert np.allclose(nav.att_err[0], r.phi_errors(d)[-1], atol=1e-12)
    # the start attitude the estimate implies: the same base attitude error at t = 0
    assert np.allclose(phi_between(quat_to_mat(st.q_ns_t0), quat_to_mat(d.q_ns0)), r.phi_errors(d)[-1], atol=1e-9)


@pytest.mark.parametrize("args, msg", [
    (["--duration", "20"], "not a time with a unit"),
    (["--duration", "2 h"], "longer than the data"),
    (["--duration", "1 parsec"], "unknown unit"),
    (["--block", "0 s"], "must be positive"),
    (["--zupt-sigma", "x"], "not a number"),
    (["--gyro-bias", "0.01 deg"], "is an angle, expected a rate"),
])
def test_cli_bad_input(dataset, capsys, args, msg):
    path, _ = dataset
    assert main(["align", str(path)] + args) == 2
    err = capsys.readouterr().err
    assert msg in err and "Traceback" not in err


def test_cli_missing_dataset_and_bad_state_file(tmp_path, capsys):
    assert main(["align", str(tmp_path / "nope.npz")]) == 2
    assert "not found" in capsys.readouterr().err
    bad = tmp_path / "s.json"
    bad.write_text(json.dumps({"format": "something else"}))
    with pytest.raises(InputError, match="not a rins-cal aligned state"):
        read_aligned_state(bad)


def test_strapdown_compensates_scale_factor_and_misalignment(jo, field):
    """With the true M = K + A of both triads given, the turning IMU integrates as if ideal;
    without, a 10 ppm / 10 arcsec IMU is off by about 1e-4 rad after a few turns."""
    from rins_cal.sensors import _offdiag

    e = SensorErrors(gyro_scale=np.array([10.0, -7.0, 5.0]) * units.PPM,
                     gyro_misalign=_offdiag(np.array([1, -2, 3, -1, 2, -3]) * 10 * units.ARCSEC),
                     accel_scale=np.array([-5.0, 8.0, 10.0]) * units.PPM,
                     accel_misalign=_offdiag(np.array([-3, 1, 2, -2, 3, -1]) * 10 * units.ARCSEC))
    d = simulate(_sc(jo, "jo2023-16", 10.0), e, duration=600.0, field_n=field)
    site = site_from_meta(d.meta)
    jump = rate_jumps(timeline_from_meta(d.meta), d.n, d.rate_hz)
    rn, re = principal_radii(site.lat, site.alt)
    out = []
    for mg, ma in ((np.linalg.inv(e.gyro_matrix), np.linalg.inv(e.accel_matrix)), (np.eye(3), np.eye(3))):
        q, v, prev = d.q_ns0.copy(), np.zeros(3), np.zeros(6)
        buf = [np.empty((3, 3)), np.empty((3, 3)), np.empty((2, 3, 3, 3)), np.empty((2, 3, 3, 3))]
        strapdown_block(d.dtheta, d.dv, jump, 0, d.n, d.dt, q, v, prev, np.zeros(3), np.zeros(3), mg, ma,
                        site.w_ie_n, site.g_n, 1 / rn, 1 / re, math.tan(site.lat), *buf, np.zeros(3))
        out.append(np.abs(phi_between(quat_to_mat(q), quat_to_mat(d.q_ns[-1]))).max())
    assert out[0] < 1e-8 and out[1] > 3e-5
