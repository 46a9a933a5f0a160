"""The fit's report on its own health: is the model the data's model?

* **chi2 per sensor and segment kind** — the whitened block residuals (time-varying states
  included) of the gyro and accelerometer stops and turns. Its expectation is not the
  number of residuals: every estimated coordinate and every state absorbs part of them.
  The expected value of a group is ``sum (3 - tr(A_i P_i A_i^T))`` over its block factors
  (``A_i`` the factor's whitened Jacobian, ``P_i`` the joint posterior of its variables from
  ``Marginals``: the leverage of the block), and the range is that expectation
  ``+- 3 sqrt(2 expectation)`` (chi2 of that many degrees of freedom, about 3 sigma).
* **estimates against their priors** — a nuisance coordinate against its data-sheet prior
  (z = estimate / prior sigma, warned beyond 4), an estimated term against its data-sheet
  magnitude (warned beyond 5: larger than the data sheet makes plausible).
* **turn-angle residuals** — the gyro residual of each turn along the turn axis (arcsec,
  and against its sigma): a turn that did not reach the commanded angle, or a rate profile
  that the segment table does not describe, shows here first.
* **rejected blocks** — blocks whose whitened residual norm is beyond the robust (Huber)
  threshold: down-weighted, listed with their time and sensor.

Outside a range is a warning in the printout and the calibration file; ``rins-cal fit
--strict`` then exits with status 3.
"""
from __future__ import annotations

import math

import gtsam
import numpy as np

from .. import units

__all__ = ["consistency_report", "STRICT_EXIT"]

#: exit status of ``rins-cal fit --strict`` when the consistency report has warnings
STRICT_EXIT = 3
Z_NUISANCE = 4.0
Z_ESTIMATE = 5.0


def _leverages(g, values, n) -> np.ndarray:
    """tr(A P A^T) of the block factors (the first ``n`` factors of the graph, 3 rows each):
    the diagonal of the hat matrix ``J H^-1 J^T`` summed per factor, from the sparse
    Jacobian of the linearised graph (``H = J^T J``; dense up to 2500 columns, with numpy
    alone: scipy's import would cost a fresh ``rins-cal fit`` half a second; beyond, one
    sparse LU)."""
    lin = g.linearize(values)
    ij = lin.sparseJacobian_()
    ncol = values.dim()
    keep = ij[1] <= ncol                      # the last column is the right-hand side
    r = ij[0][keep].astype(np.int64) - 1
    c = ij[1][keep].astype(np.int64) - 1
    v = np.asarray(ij[2][keep], dtype=float)
    if ncol <= 2500:                          # exact, dense
        return _dense_leverages(_Rows(r, c, v), ncol, 3 * n).reshape(n, 3).sum(axis=1)
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    J = sp.csc_matrix((v, (r, c)), shape=(int(ij[0].max()), ncol))
    H = (J.T @ J).tocsc()
    Jb = J[:3 * n]
    # larger graphs: the group sums only are needed; Hutchinson's estimator of
    # tr(J_g H^-1 J_g^T) with Rademacher probes, per group of blocks (see consistency_report)
    lu = spla.splu(H, permc_spec="MMD_AT_PLUS_A")
    return lu, Jb


class _Rows:
    """A sparse matrix from (row, column, value) triplets, its rows grouped by their number of
    entries: ``groups(rows_below)`` yields (rows (R,), columns (R, k), values (R, k))."""

    def __init__(self, r, c, v):
        order = np.argsort(r, kind="stable")
        self.r, self.c, self.v = r[order], c[order], v[order]
        self.rows, first, self.count = np.unique(self.r, return_index=True, return_counts=True)
        self.first = first

    def groups(self, below=None):
        sel = np.ones(len(self.rows), dtype=bool) if below is None else self.rows < below
        for k in np.unique(self.count[sel]):
            pick = np.flatnonzero(sel & (self.count == k))
            idx = self.first[pick][:, None] + np.arange(k)[None, :]
            yield self.rows[pick], self.c[idx], self.v[idx]


def _dense_leverages(J: _Rows, ncol: int, m: int) -> np.ndarray:
    """diag(J H^-1 J^T) for the first ``m`` rows of a sparse ``J``, ``H = J^T J``: ``H`` summed
    from the rows' outer products, ``H = L L^T`` (Cholesky), the rows of ``J L^-T`` squared
    and summed (the triangular inverse once, then a gather per row: a tenth of the work of
    solving for every row of ``J``); a general solve where ``H`` is not numerically positive
    definite."""
    H = np.zeros(ncol * ncol)
    for _, C, V in J.groups():
        H += np.bincount((C[:, :, None] * ncol + C[:, None, :]).ravel(),
                         weights=(V[:, :, None] * V[:, None, :]).ravel(), minlength=ncol * ncol)
    H = H.reshape(ncol, ncol)
    out = np.zeros(m)
    try:
        low = np.linalg.cholesky(H)
        inv_t = np.ascontiguousarray(np.linalg.inv(low).T)      # row j: column j of L^-1
    except np.linalg.LinAlgError:
        Jb = np.zeros((m, ncol))
        for rows, C, V in J.groups(m):
            np.add.at(Jb, (np.repeat(rows, C.shape[1]), C.ravel()), V.ravel())
        X = np.linalg.solve(H, Jb.T)
        return np.einsum("ij,ji->i", Jb, X)
    for rows, C, V in J.groups(m):
        step = max(1, (1 << 21) // max(1, C.shape[1] * ncol))   # a few MB of gathered columns at once
        for a in range(0, len(rows), step):
            W = np.einsum("rk,rkj->rj", V[a:a + step], inv_t[C[a:a + step]])
            out[rows[a:a + step]] = np.einsum("rj,rj->r", W, W)
    return out


def _hutchinson(lu, Jb, stop, B, probes: int = 8) -> np.ndarray:
    """Per-block leverages whose group sums (sensor x stop/turn) are Hutchinson estimates;
    each block of a group gets the group mean."""
    rng = np.random.default_rng(12345)
    out = np.zeros(2 * B)
    for sensor in (0, 1):
        for sel in (stop, ~stop):
            blocks = np.flatnonzero(sel)
            if blocks.size == 0:
                continue
            rows = (6 * blocks[:, None] + 3 * sensor + np.arange(3)[None, :]).ravel()
            Jg = Jb[rows]
            Z = rng.choice([-1.0, 1.0], size=(len(rows), probes))
            V = (Jg.T @ Z)
            X = lu.solve(np.asarray(V))
            tr = float(np.mean(np.sum(np.asarray(V) * X, axis=0)))
            out[2 * blocks + sensor] = tr / blocks.size
    return out


def consistency_report(pb, g, values, eg, ea, res) -> dict:
    st = pb.model.stats
    B = len(eg)
    warnings = []
    lev = _leverages(g, values, 2 * B)
    if isinstance(lev, tuple):
        lev = _hutchinson(lev[0], lev[1], st.is_stop, B)
    lev_g = lev[0:2 * B:2] if len(lev) >= 2 * B else np.zeros(B)
    lev_a = lev[1:2 * B:2] if len(lev) >= 2 * B else np.zeros(B)
    stop = st.is_stop
    k_rob = pb.opt.robust if pb.opt.robust and pb.opt.robust > 0 else math.inf
    ng = np.linalg.norm(eg, axis=1)
    na = np.linalg.norm(ea, axis=1)
    rejected = []
    for sensor, nrm in (("gyro", ng), ("accel", na)):
        for i in np.flatnonzero(nrm > k_rob):
            rejected.append({"sensor": sensor, "block": int(i), "t0": float(st.t_lo[i]), "t1": float(st.t_hi[i]),
                             "norm": float(nrm[i]), "weight": float(k_rob / nrm[i])})
    from .stats import NOISE_FLOOR
    floored = {"gyro": bool(np.all(st.sigma_gyro <= NOISE_FLOOR[0] * math.sqrt(st.dt) * (1 + 1e-9))),
               "accel": bool(np.all(st.sigma_accel <= NOISE_FLOOR[1] * math.sqrt(st.dt) * (1 + 1e-9)))}
    groups = {}
    for name, e, lv, nrm, sel in (("gyro_stops", eg, lev_g, ng, stop), ("gyro_turns", eg, lev_g, ng, ~stop),
                                  ("accel_stops", ea, lev_a, na, stop), ("accel_turns", ea, lev_a, na, ~stop)):
        use = sel & (nrm <= k_rob)
        n = int(3 * use.sum())
        if n == 0:
            continue
        chi2 = float(np.sum(e[use] ** 2))
        used = 0.0
        edge_states = pb.states.quant_gyro is not None or bool(pb.states.wobble)
        if name == "gyro_turns" and getattr(st, "path_edges", None) is not None and not edge_states:
            # what a gyro-read turn path takes (fit.path); where the graph has states at the
            # block edges (quantisation remainders, wobble) their leverage already holds it
            used = float(np.sum(st.path_edges[use]))
        expect = float(max(np.sum(3.0 - lv[use]) - used, 1.0))
        half = 3.0 * math.sqrt(2.0 * expect)
        lo, hi = max(0.0, expect - half), expect + half
        ok = lo <= chi2 <= hi
        groups[name] = {"n": n, "chi2": chi2, "expected": expect, "range": [lo, hi], "chi2_over_expected": chi2 / expect,
                        "ok": ok}
        if floored[name.split("_")[0]]:
            # a noise-free (simulated) sensor: its noise is the floor, the chi2 cannot be judged
            groups[name]["ok"] = None
            groups[name]["note"] = "noise at the floor (a noise-free sensor): not judged"
            continue
        if not ok:
            warnings.append(f"{name}: chi2 {chi2:.1f} outside its expected range [{lo:.1f}, {hi:.1f}] "
                            f"(chi2/expected {chi2 / expect:.2f}): the data are not the model's "
                            + ("(unmodelled drift, bias instability or base motion?)" if chi2 > hi
                               else "(noise over-estimated?)"))
    # estimates against priors
    priors = []
    for k, name in enumerate(res.nuisance_names):
        s = math.sqrt(res.nuisance_prior[k, k])
        z = float(res.nuisance_estimate[k] / s) if s > 0 else 0.0
        priors.append({"name": name, "kind": "nuisance", "z": z})
        if abs(z) > Z_NUISANCE:
            warnings.append(f"nuisance {name}: {z:+.1f} sigma from its data-sheet prior")
    ref = np.concatenate([pb._ref(pb.gb), pb._ref(pb.ab)])
    for k, name in enumerate(res.names):
        z = float(res.estimate[k] / ref[k]) if ref[k] > 0 else 0.0
        priors.append({"name": name, "kind": "estimate", "z": z})
        if abs(z) > Z_ESTIMATE:
            warnings.append(f"{name}: {z:+.1f} x its data-sheet magnitude")
    # turn-angle residuals: gyro residual of each turn along its axis
    turns = []
    segs = st.segments
    sig_blk = 1.0 / pb.wg                               # (B, 3) block sigma of the white noise
    for s_idx in np.flatnonzero(segs.kind == 1):
        blk = np.flatnonzero(st.seg == s_idx)
        if blk.size == 0:
            continue
        axis_s = segs.mat_bs0[s_idx].T @ segs.axis_b[s_idx]
        r = np.sum(eg[blk] * sig_blk[blk], axis=0)      # unwhitened residual (model - data), rad
        ang = float(axis_s @ r)
        sig = float(math.sqrt(np.sum((sig_blk[blk] * axis_s) ** 2)))
        turns.append({"segment": int(s_idx), "t0": float(segs.t0[s_idx]),
                      "angle": float(st.turn_angle[s_idx] if st.turn_angle is not None
                                     else segs.rate[s_idx] * segs.duration[s_idx]),
                      "residual": -ang, "residual_arcsec": -ang / units.ARCSEC, "z": -ang / sig if sig > 0 else 0.0})
    bad = [t for t in turns if abs(t["z"]) > 5.0]
    if bad:
        worst = max(bad, key=lambda t: abs(t["z"]))
        warnings.append(f"{len(bad)} turn(s) with an angle residual beyond 5 sigma (worst {worst['residual_arcsec']:+.2f} "
                        f"arcsec at t = {worst['t0']:.0f} s, {worst['z']:+.1f} sigma): turn angle or rate profile "
                        "not what the segment table says")
    if rejected:
        warnings.append(f"{len(rejected)} block(s) down-weighted by the robust loss (whitened norm > {k_rob:g}): "
                        "spikes or unmodelled jumps; see consistency.rejected")
    return {"groups": groups, "priors": priors, "turns": turns, "rejected": rejected, "warnings": warnings,
            "robust_threshold": None if math.isinf(k_rob) else k_rob}
