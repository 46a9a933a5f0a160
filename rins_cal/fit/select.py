"""Automatic choice of the bias model (``--bias-model auto``) from the data.

Bias instability with a correlation time of an hour is invisible in the Allan deviation of
stops that last 40 minutes (its signature peaks near 1.9 tau_c), but the calibration sees
it: the biases of stops hours apart differ by more than the noise allows. The choice is
therefore a likelihood comparison on the block sums of the fit itself:

1. the fit with constant biases runs first; the likelihood below is evaluated at two typical
   instabilities of each sensor (a screen: where neither raises it, the biases stay
   constant at little cost);
2. otherwise the **restricted (REML) log-likelihood** of the block sums is evaluated for a
   Gauss-Markov bias instability of stationary sigma ``s`` and correlation time ``tau`` on a
   grid, the linear coordinates of the fit (estimated terms, nuisance terms with their
   priors, base attitude) integrated out at the constant fit's linearisation:
   ``-2 log L = r' Q r + log det C + log det(J' C^-1 J + Pi)``, ``C`` the exact covariance of
   the block sums (:func:`rins_cal.fit.crb_process.axis_covariances`: the white noise and
   quantisation the noise analysis found, the instability; the modelled wobble per axis),
   each sensor axis on its own (B x B matrices, so the grid costs little);
3. the Gauss-Markov model is chosen when it improves ``-2 log L`` over ``s = 0`` by more
   than ``THRESHOLD`` (two parameters, 99.9 % of chi2_2: 13.8); its ``(s, tau)`` are the
   maximum-likelihood grid values. They are reported in the printout and the calibration
   file (``bias_model``).
"""
from __future__ import annotations

import math

import numpy as np

from .. import units
from .crb_process import Processes, axis_covariances, wobble_functionals

__all__ = ["choose_bias_model", "THRESHOLD"]

THRESHOLD = 13.8
SIGMA_GRID = {"gyro": 0.002 * units.DEG_PER_H * np.array([0.125, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0]),
              "accel": 3.0 * units.UG * np.array([0.125, 0.25, 0.5, 0.75, 1.0, 1.5, 2.0, 3.0, 5.0, 8.0, 15.0, 30.0])}
TAU_GRID = units.HOUR * np.array([0.25, 0.5, 1.0, 2.0, 4.0, 8.0])


def _linear_problem(pb, values):
    """Residuals (data minus model, at the linearisation point plus J x) and Jacobian of the
    block sums, rows ordered block by block [gyro xyz, accel xyz]; prior information Pi."""
    from gtsam.symbol_shorthand import A as KA
    from gtsam.symbol_shorthand import G as KG
    from gtsam.symbol_shorthand import R as KR
    xg, xa = values.atVector(KG(0)), values.atVector(KA(0))
    mat_bn = values.atRot3(KR(0)).matrix().T
    J, e = pb.dense(xg, xa, mat_bn, pb.ell_of(values), with_ell=False)
    B = pb.model.n_blocks
    w = np.concatenate([pb.wg.ravel(), pb.wa.ravel()])
    Jd = J[:6 * B] / w[:, None]
    r = -e / w
    x = np.concatenate([xg, xa, np.zeros(3)])
    r = r + Jd @ x                     # the linear model about zero: r = J x + noise
    order = np.concatenate([np.arange(B)[:, None] * 3 + np.arange(3)[None, :],
                            3 * B + np.arange(B)[:, None] * 3 + np.arange(3)[None, :]], axis=1).ravel()
    Pi = np.diag(J[6 * B:].T @ J[6 * B:]) + 1e-10
    return r[order], Jd[order], Pi


def _reml(r, J, Pi, blocks) -> float:
    """-2 log of the restricted likelihood; the covariance of the rows ``j::6`` is ``blocks[j]``
    (the six sensor axes independent). numpy alone (the Cholesky factor for the determinant,
    refusing a matrix that is not positive definite; a solve for the rest): the matrices are
    a few hundred rows, and scipy.linalg would cost a fresh ``rins-cal fit`` its import."""
    ci_r = np.empty_like(r)
    ci_J = np.empty_like(J)
    logdet = 0.0
    for j, c in enumerate(blocks):
        low = np.linalg.cholesky(c)
        sol = np.linalg.solve(c, np.column_stack([r[j::6], J[j::6]]))
        ci_r[j::6] = sol[:, 0]
        ci_J[j::6] = sol[:, 1:]
        logdet += 2.0 * float(np.sum(np.log(np.diag(low))))
    A = J.T @ ci_J + np.diag(Pi)
    b = J.T @ ci_r
    ca = np.linalg.cholesky(A)
    quad = float(r @ ci_r - b @ np.linalg.solve(A, b))
    return quad + logdet + 2.0 * float(np.sum(np.log(np.diag(ca))))


def _wobble_blocks(st, mean_sb, f_b, wobble) -> list:
    """The wobble's covariance of each sensor axis alone (the coupling between axes left out:
    the choice needs the variance each axis sees, not the exact joint likelihood)."""
    B = len(st.t_lo)
    if not wobble or wobble[0] <= 0:
        return [0.0] * 6
    k_int, k_edge, _ = wobble_functionals(st.t_lo, st.t_hi, wobble[0], wobble[1])
    D = np.zeros((B, B + 1))
    D[np.arange(B), np.arange(B)] = -1.0
    D[np.arange(B), np.arange(B) + 1] = 1.0
    N = mean_sb @ np.array([[0.0, -f_b[2], f_b[1]], [f_b[2], 0.0, -f_b[0]], [-f_b[1], f_b[0], 0.0]])
    out = []
    for i in range(3):
        out.append(sum((mean_sb[:, i, ax][:, None] * D) @ k_edge @ (mean_sb[:, i, ax][:, None] * D).T
                       for ax in range(3)))
    for i in range(3):
        out.append(sum(np.outer(N[:, i, ax], N[:, i, ax]) * k_int for ax in range(3)))
    return out


def choose_bias_model(pb, values, consistency: dict | None = None, wobble=None) -> dict:
    """The bias model the data call for: ``{"gyro": (sigma, tau) or None, "accel": ...,
    "table": [lines], "screen": {...}}``."""
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):      # small matrices: BLAS threads only cost
        return _choose(pb, values, consistency, wobble)


def _choose(pb, values, consistency, wobble) -> dict:
    st = pb.model.stats
    out = {"gyro": None, "accel": None, "table": []}
    r, J, Pi = _linear_problem(pb, values)
    qg = np.sqrt(12.0) * (st.quant_gyro if st.quant_gyro is not None else np.zeros(3))
    qa = np.sqrt(12.0) * (st.quant_accel if st.quant_accel is not None else np.zeros(3))
    base = dict(gyro_arw=st.sigma_gyro / math.sqrt(st.dt), accel_vrw=st.sigma_accel / math.sqrt(st.dt),
                gyro_quantum=qg, accel_quantum=qa)
    mat_nb = pb.nominal
    mean_sb = pb.model.Phi / np.maximum(pb.model.h, 1e-12)[:, None, None]
    f_b = mat_nb.T @ (-pb.model.site.g_n)
    count = st.count.astype(float)

    wob = _wobble_blocks(st, mean_sb, f_b, wobble)

    def m2ll(gyro, accel):
        p = Processes(**base, gyro_gm=gyro or (0.0, 1.0), accel_gm=accel or (0.0, 1.0))
        blocks = [c + w for c, w in zip(axis_covariances(st.t_lo, st.t_hi, count, st.dt, p), wob)]
        return _reml(r, J, Pi, blocks)

    chosen = {"gyro": None, "accel": None}
    ref = m2ll(None, None)
    # a cheap screen: two typical instabilities; the full grid only where either helps
    need = {}
    for sensor in ("gyro", "accel"):
        trial = []
        for s in SIGMA_GRID[sensor][[4, 7]]:
            gm = (float(s), units.HOUR)
            trial.append(m2ll(gm, None) if sensor == "gyro" else m2ll(None, gm))
        need[sensor] = min(trial) < ref - 2.0
    out["screen"] = need
    if not any(need.values()):
        out["table"].append("constant biases: a Gauss-Markov instability of typical size (0.002-0.006 deg/h, "
                            "3-9 ug, 1 h) does not raise the likelihood of the block sums")
        return out
    for sensor in ("gyro", "accel"):
        if not need[sensor]:
            out["table"].append(f"{sensor}: constant biases (no likelihood gain at typical instabilities)")
            continue
        best = (ref, None)
        tau0 = units.HOUR
        for s in SIGMA_GRID[sensor]:
            par = dict(chosen, **{sensor: (float(s), tau0)})
            v = m2ll(par["gyro"], par["accel"])
            if v < best[0]:
                best = (v, (float(s), tau0))
        if best[1] is not None:
            s0 = best[1][0]
            for tau in TAU_GRID:
                for s in s0 * np.array([0.67, 1.0, 1.5]):
                    par = dict(chosen, **{sensor: (float(s), float(tau))})
                    v = m2ll(par["gyro"], par["accel"])
                    if v < best[0]:
                        best = (v, (float(s), float(tau)))
        gain = ref - best[0]
        unit, scale = ("deg/h", units.DEG_PER_H) if sensor == "gyro" else ("ug", units.UG)
        if best[1] is not None and gain > THRESHOLD:
            chosen[sensor] = best[1]
            out["table"].append(f"{sensor}: Gauss-Markov bias instability, sigma {best[1][0] / scale:.3g} {unit}, "
                                f"correlation {best[1][1] / units.HOUR:.3g} h (-2 log L lower by {gain:.1f} than "
                                f"constant biases; threshold {THRESHOLD})")
            ref = best[0]
        else:
            out["table"].append(f"{sensor}: constant biases (a Gauss-Markov instability improves -2 log L by only "
                                f"{max(gain, 0.0):.1f}; threshold {THRESHOLD})")
    out.update(chosen)
    return out
