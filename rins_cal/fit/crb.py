"""Cramer-Rao bound of a calibration from the Fisher information of the raw samples.

A separate code path from the estimator: the sensitivities of every raw sample
(``dtheta_k``, ``dv_k``) to every parameter are obtained by central differences of the
*simulator* (:func:`rins_cal.simulate.simulate`, noise off), not from the estimator's
block model, and the Fisher information is summed over the samples with the white-noise
variances ``ARW^2 dt`` and ``VRW^2 dt``. The parameters are the fit's own coordinates
(the estimated terms, the nuisance coordinates with their data-sheet prior, the base
attitude rotation with its prior, and ``log T_th`` when the thermal gradient is
estimated), so the bound compares one to one with the fit's ``Marginals``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from ..procedure import Procedure, simulate_procedure
from ..rotation import rotvec_to_mat
from ..sensors import ErrorTable, SensorErrors, from_vector, to_vector
from .estimate import DEFAULT_MAGNITUDE, FitOptions, _nonsingular_prior
from .terms import build_basis, parse_model

__all__ = ["CramerRao", "cramer_rao"]


@dataclass
class CramerRao:
    names: list           # estimated coordinates, then nuisance, base (3), log T_th
    cov: np.ndarray       # inverse Fisher information (with the priors of nuisance and base)
    n_est: int

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))[:self.n_est]


def cramer_rao(scenario, procedure: Procedure, errors: SensorErrors, model: str, *,
               prior: ErrorTable | None = None, options: FitOptions | None = None,
               arw: float | None = None, vrw: float | None = None, estimate_tau: bool | None = None) -> CramerRao:
    """CRB of the coordinates of ``model`` for the truth ``errors`` on ``procedure`` at the site
    and sample rate of ``scenario``. ``arw``/``vrw`` default to the truth's noise densities."""
    sj = sample_jacobian(scenario, procedure, errors, model, prior=prior, options=options, estimate_tau=estimate_tau)
    dt = 1.0 / scenario.rate_hz
    arw = errors.gyro_arw if arw is None else arw
    vrw = errors.accel_vrw if vrw is None else vrw
    w = np.concatenate([np.full(3, 1.0 / (arw ** 2 * dt)), np.full(3, 1.0 / (vrw ** 2 * dt))])
    fisher = np.einsum("kip,i,kiq->pq", sj.J, w, sj.J) + np.diag(sj.prior_info)
    return CramerRao(sj.names, np.linalg.inv(fisher), sj.p)


@dataclass
class SampleJacobian:
    J: np.ndarray            # (n, 6, n_par): d(dtheta_k, dv_k) / d(coordinate)
    names: list
    p: int                   # estimated coordinates (first)
    prior_info: np.ndarray   # (n_par,) prior information of each coordinate (0: none)


def sample_jacobian(scenario, procedure: Procedure, errors: SensorErrors, model: str, *,
                    prior: ErrorTable | None = None, options: FitOptions | None = None,
                    estimate_tau: bool | None = None, reduce=None) -> SampleJacobian:
    """Sensitivities of every raw sample to the fit's coordinates, by central differences of
    the simulator (noise and processes off), and the priors of the coordinates. ``reduce``
    maps the (n, 6) samples of each run to what the bound is of (e.g. block sums)."""
    options = options or FitOptions()
    prior = prior or scenario.errors
    spec = parse_model(model)
    pc = _nonsingular_prior(prior)
    gb = build_basis(spec, prior, "gyro", prior_cov=pc)
    ab = build_basis(spec, prior, "accel", prior_cov=pc)
    E = np.hstack([gb.est, ab.est])
    N = np.hstack([gb.nui, ab.nui])
    nvar = np.concatenate([np.diag(gb.nui_cov), np.diag(ab.nui_cov)])
    thermal = spec.thermal if estimate_tau is None else estimate_tau
    p, q = E.shape[1], N.shape[1]
    n_par = p + q + 3 + (1 if thermal else 0)
    theta0 = to_vector(errors)
    quiet = replace(errors, gyro_arw=0.0, accel_vrw=0.0)
    mat_nb0 = np.asarray(scenario.mat_nb, dtype=float)
    refs = np.concatenate([[_ref(n, prior) for n in gb.names[:gb.p]], np.sqrt(np.diag(gb.nui_cov)),
                           [_ref(n, prior) for n in ab.names[:ab.p]], np.sqrt(np.diag(ab.nui_cov))])
    # column order: est_g, nui_g, est_a, nui_a -> reorder to est, nui below
    cols = np.hstack([gb.est, gb.nui, ab.est, ab.nui])
    order = (list(range(gb.p)) + list(range(gb.p + gb.q, gb.p + gb.q + ab.p)) + list(range(gb.p, gb.p + gb.q))
             + list(range(gb.p + gb.q + ab.p, gb.p + gb.q + ab.p + ab.q)))
    cols = cols[:, order]
    refs = refs[order]

    field_n = scenario.field_n()

    def run(theta, mat_nb, tau):
        e = from_vector(theta, thermal_tau=tau)
        d = simulate_procedure(scenario.with_(mat_nb=mat_nb), procedure, e, field_n=field_n)
        y = np.hstack([d.dtheta, d.dv])
        return y if reduce is None else reduce(y)

    jac = []
    for k in range(p + q):
        h = 0.01 * refs[k]
        yp = run(theta0 + h * cols[:, k], mat_nb0, quiet.thermal_tau)
        ym = run(theta0 - h * cols[:, k], mat_nb0, quiet.thermal_tau)
        jac.append((yp - ym) / (2 * h))
    for k in range(3):
        h = 1e-5
        dv = np.zeros(3)
        dv[k] = h
        yp = run(theta0, mat_nb0 @ rotvec_to_mat(dv), quiet.thermal_tau)
        ym = run(theta0, mat_nb0 @ rotvec_to_mat(-dv), quiet.thermal_tau)
        jac.append((yp - ym) / (2 * h))
    if thermal:
        h = 0.01
        yp = run(theta0, mat_nb0, quiet.thermal_tau * math.exp(h))
        ym = run(theta0, mat_nb0, quiet.thermal_tau * math.exp(-h))
        jac.append((yp - ym) / (2 * h))
    J = np.stack(jac, axis=-1)                        # (n, 6, n_par)
    prior_info = np.zeros(n_par)
    prior_info[p:p + q] = 1.0 / nvar
    prior_info[p + q:p + q + 3] = 1.0 / np.array([options.base_tilt, options.base_tilt, options.base_heading]) ** 2
    names = (gb.names[:gb.p] + ab.names[:ab.p] + gb.names[gb.p:] + ab.names[ab.p:]
             + ["base.tilt_E", "base.tilt_N", "base.heading"] + (["log_thermal_tau"] if thermal else []))
    return SampleJacobian(J, names, p, prior_info)


def _ref(name, table):
    return DEFAULT_MAGNITUDE[name.split(".")[0]]
