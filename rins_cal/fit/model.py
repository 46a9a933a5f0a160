"""The estimator's measurement model of the block sums, exact, with analytic Jacobians.

For a block spanning ``[t_a, t_b]`` (IMU frame s, the sums of the increments):

    gyro:   y_g = (I + K_g + A_g) W + b_g h + G_th Tau + S_m Bs + noise
    accel:  y_a = (I + K_a + A_a) F + b_a h + noise

    W   = Int (mat_sb(t) mat_bn w_ie_n + w_bs_s(t)) dt      Earth rate, exactly, plus the gimbal rate
    F   = Int mat_sb(t) mat_bn (-g_n) dt                     specific force of the static base
    Bs  = Int mat_sb(t) (mat_bn B_n + B_coil_b) dt           geomagnetic plus applied field
    Tau = Int tau(t) dt,   tau' = (u_s(t) - tau) / T_th,  u_s = mat_sb(t) mat_bn (0, 0, -1)

with h = t_b - t_a and the thermal state settled in the start attitude. The attitude of
the IMU in the base, ``mat_sb(t)``, is known from the gimbal (the segment table); within
a turn about the base axis a at rate r it is ``mat_s0b R(a, -r tau)`` and every integral
is in closed form. A turn of any other rate profile is a chain of such pieces along the
path the data show (:mod:`rins_cal.fit.path`). The base attitude ``nRb`` is unknown (levelled and pointed only
approximately); it is a variable of the fit, perturbed on the right:
``nRb <- nRb Exp(delta)``, so ``d(mat_bn x_n)/d delta = [mat_bn x_n x]``.

Because the thermal ODE is linear, ``tau(t) = Lambda(t) u_b`` with a 3x3 ``Lambda`` that
depends only on the attitude history and T_th; ``Lambda`` and its derivative with respect
to ``log T_th`` are propagated in closed form segment by segment (stops: exponential
approach; turns: the first-order lag driven by ``c0 + c1 cos + c2 sin``).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..rotation import skew
from ..sensors import OFFDIAG, PARAM_BLOCKS
from .stats import BlockStats

__all__ = ["CalModel", "SiteVectors", "thermal_integrals"]

_PB = PARAM_BLOCKS


@dataclass(frozen=True)
class SiteVectors:
    """Navigation-frame vectors of the site: Earth rate, gravity, geomagnetic field."""

    w_ie_n: np.ndarray
    g_n: np.ndarray
    field_n: np.ndarray

    @property
    def down_n(self) -> np.ndarray:
        """Unit gravity direction (the thermal model's u_g), ENU."""
        return self.g_n / np.linalg.norm(self.g_n)


class CalModel:
    """Closed-form regressors of every block of ``stats``; evaluates predictions and Jacobians."""

    def __init__(self, stats: BlockStats, site: SiteVectors):
        self.stats = stats
        self.site = site
        # the turns along their measured paths where the statistics have them (fit.path):
        # every segment of the model turns at a constant rate
        segs = stats.path if stats.path is not None else stats.segments
        self.segments = segs
        self.n_blocks = len(stats.start)
        # pieces: (block, segment, local start, local end, weight) where a block crosses
        # segments; a dropped sample inside a block is a piece of weight -1
        lo, hi = stats.t_lo, stats.t_hi
        seg_end = segs.t0 + segs.duration
        seg_end[-1] = max(seg_end[-1], hi[-1])
        spans = [(b, lo[b], hi[b], 1.0) for b in range(self.n_blocks)]
        if stats.gaps is not None:
            spans += [(int(b), a_, z_, -1.0) for b, a_, z_ in stats.gaps]
        pb, ps, pa, pz, pw = [], [], [], [], []
        for b, t_a, t_b, w in spans:
            i0 = int(np.clip(np.searchsorted(segs.t0, t_a, side="right") - 1, 0, len(segs) - 1))
            i1 = int(np.clip(np.searchsorted(segs.t0, t_b, side="left") - 1, 0, len(segs) - 1))
            for i in range(i0, max(i0, i1) + 1):
                a_, z_ = max(t_a, segs.t0[i]), min(t_b, seg_end[i])
                if z_ - a_ > 1e-9 or (i == i0 and i1 <= i0):
                    pb.append(b); ps.append(i); pa.append(a_ - segs.t0[i]); pz.append(z_ - segs.t0[i]); pw.append(w)
        self.p_block = np.array(pb, dtype=np.int64)
        self.p_seg = np.array(ps, dtype=np.int64)
        self.p_ta = np.array(pa)
        self.p_tb = np.array(pz)
        self.p_w = np.array(pw)
        self.p_h = self.p_tb - self.p_ta
        # per-segment forcing of the IMU-frame projection: mat_sb(t) = F0 + F1 cos + F2 sin
        m0t = np.transpose(segs.mat_bs0, (0, 2, 1))
        a = segs.axis_b
        turn = segs.kind == 1
        aa = np.einsum("si,sj->sij", a, a)
        eye = np.broadcast_to(np.eye(3), aa.shape)
        c0 = np.where(turn[:, None, None], aa, eye)
        c1 = np.where(turn[:, None, None], eye - aa, 0.0)
        c2 = np.where(turn[:, None, None], -skew(a), 0.0)
        self.F0 = m0t @ c0
        self.F1 = m0t @ c1
        self.F2 = m0t @ c2
        self.rate = np.where(turn, segs.rate, 0.0)
        self.gim_s = np.einsum("sij,sj->si", m0t, a * self.rate[:, None])
        # per-piece integrals of cos and sin of the turn angle, and Phi = Int mat_sb dt
        r = self.rate[self.p_seg]
        th_a = r * self.p_ta
        th_b = r * self.p_tb
        rs = np.where(r != 0, r, 1.0)
        self.p_C = np.where(r != 0, (np.sin(th_b) - np.sin(th_a)) / rs, self.p_h)
        self.p_S = np.where(r != 0, (np.cos(th_a) - np.cos(th_b)) / rs, 0.0)
        phi_p = (self.F0[self.p_seg] * self.p_h[:, None, None] + self.F1[self.p_seg] * self.p_C[:, None, None]
                 + self.F2[self.p_seg] * self.p_S[:, None, None])
        nb = self.n_blocks
        w = self.p_w
        self.h = np.zeros(nb)
        np.add.at(self.h, self.p_block, w * self.p_h)
        self.Phi = np.zeros((nb, 3, 3))
        np.add.at(self.Phi, self.p_block, w[:, None, None] * phi_p)
        self.gim = np.zeros((nb, 3))
        np.add.at(self.gim, self.p_block, self.gim_s[self.p_seg] * (w * self.p_h)[:, None])
        self.coil = np.zeros((nb, 3))
        np.add.at(self.coil, self.p_block, w[:, None] * np.einsum("pij,pj->pi", phi_p, segs.field_b[self.p_seg]))
        self._thermal_cache: tuple | None = None
        self._reg_cache: tuple | None = None
        self._geo_cache: tuple | None = None

    # ------------------------------------------------------------------ thermal
    def thermal(self, log_tau: float):
        """Block integrals ``Int Lambda dt`` (B, 3, 3) and their derivative in log T_th."""
        if self._thermal_cache is not None and self._thermal_cache[0] == log_tau:
            return self._thermal_cache[1], self._thermal_cache[2]
        lam, dlam = thermal_integrals(self, math.exp(log_tau))
        self._thermal_cache = (log_tau, lam, dlam)
        return lam, dlam

    # ------------------------------------------------------------------ regressors
    def regressors(self, mat_bn: np.ndarray, log_tau: float | None):
        """Known-vector integrals for a base attitude and T_th (cached)."""
        key = (mat_bn.tobytes(), log_tau)
        if self._reg_cache is not None and self._reg_cache[0] == key:
            return self._reg_cache[1]
        reg = dict(self.geometry(mat_bn))
        u_b = mat_bn @ self.site.down_n
        if log_tau is not None:
            lam, dlam = self.thermal(log_tau)
            reg["Tau"] = lam @ u_b
            reg["dTau_dl"] = dlam @ u_b
            reg["dTau"] = lam @ skew(u_b)
        else:
            reg["Tau"] = np.zeros((self.n_blocks, 3))
            reg["dTau_dl"] = np.zeros((self.n_blocks, 3))
            reg["dTau"] = np.zeros((self.n_blocks, 3, 3))
        self._reg_cache = (key, reg)
        return reg

    def geometry(self, mat_bn: np.ndarray) -> dict:
        """Integrals that depend on the base attitude only (cached)."""
        key = mat_bn.tobytes()
        if self._geo_cache is not None and self._geo_cache[0] == key:
            return self._geo_cache[1]
        st = self.site
        w_b = mat_bn @ st.w_ie_n
        f_b = mat_bn @ (-st.g_n)
        be_b = mat_bn @ st.field_n
        geo = {
            "W": self.Phi @ w_b + self.gim,
            "F": self.Phi @ f_b,
            "Bs": self.Phi @ be_b + self.coil,
            "dW": self.Phi @ skew(w_b),          # d/d delta
            "dF": self.Phi @ skew(f_b),
            "dBs": self.Phi @ skew(be_b),
        }
        self._geo_cache = (key, geo)
        return geo

    # ------------------------------------------------------------------ model
    def gyro(self, theta: np.ndarray, mat_bn: np.ndarray, log_tau: float | None, blocks=None, jac_theta=True):
        """Predicted gyro block sums (B, 3) and Jacobians: d/d theta (B, 3, 45) (gyro blocks
        only), d/d delta (B, 3, 3), d/d log T_th (B, 3)."""
        reg = self.regressors(mat_bn, log_tau)
        sl = slice(None) if blocks is None else blocks
        W, Tau, Bs = reg["W"][sl], reg["Tau"][sl], reg["Bs"][sl]
        h = self.h[sl]
        mg = _sensor_matrix(theta, "gyro_scale", "gyro_misalign")
        gth = theta[_PB["thermal"]].reshape(3, 3)
        sm = theta[_PB["magnetic"]].reshape(3, 3)
        bg = theta[_PB["gyro_bias"]]
        pred = W @ mg.T + h[:, None] * bg + Tau @ gth.T + Bs @ sm.T
        Jd = mg @ reg["dW"][sl] + gth @ reg["dTau"][sl] + sm @ reg["dBs"][sl]
        Jl = reg["dTau_dl"][sl] @ gth.T
        if not jac_theta:
            return pred, None, Jd, Jl
        n = len(h)
        J = np.zeros((n, 3, 45))
        i3 = np.arange(3)
        J[:, i3, _PB["gyro_bias"].start + i3] = h[:, None]
        J[:, i3, _PB["gyro_scale"].start + i3] = W
        for k, (i, j) in enumerate(OFFDIAG):
            J[:, i, _PB["gyro_misalign"].start + k] = W[:, j]
        t0, m0 = _PB["thermal"].start, _PB["magnetic"].start
        for i in range(3):
            J[:, i, t0 + 3 * i:t0 + 3 * i + 3] = Tau
            J[:, i, m0 + 3 * i:m0 + 3 * i + 3] = Bs
        return pred, J, Jd, Jl

    def accel(self, theta: np.ndarray, mat_bn: np.ndarray, blocks=None, jac_theta=True):
        """Predicted accelerometer block sums (B, 3), d/d theta (B, 3, 45), d/d delta (B, 3, 3)."""
        reg = self.geometry(mat_bn)
        sl = slice(None) if blocks is None else blocks
        F = reg["F"][sl]
        h = self.h[sl]
        ma = _sensor_matrix(theta, "accel_scale", "accel_misalign")
        pred = F @ ma.T + h[:, None] * theta[_PB["accel_bias"]]
        Jd = ma @ reg["dF"][sl]
        if not jac_theta:
            return pred, None, Jd
        n = len(h)
        J = np.zeros((n, 3, 45))
        i3 = np.arange(3)
        J[:, i3, _PB["accel_bias"].start + i3] = h[:, None]
        J[:, i3, _PB["accel_scale"].start + i3] = F
        for k, (i, j) in enumerate(OFFDIAG):
            J[:, i, _PB["accel_misalign"].start + k] = F[:, j]
        return pred, J, Jd


def _sensor_matrix(theta, scale, mis):
    m = np.eye(3) + np.diag(theta[_PB[scale]])
    for k, (i, j) in enumerate(OFFDIAG):
        m[i, j] += theta[_PB[mis].start + k]
    return m


def thermal_integrals(model: CalModel, tau: float):
    """Propagate Lambda (tau = Lambda u_b) over the segments for the time constant ``tau``;
    return the block integrals of Lambda and their derivatives with respect to log(tau)."""
    segs = model.segments
    m = len(segs)
    lam0 = np.empty((m, 3, 3))
    dlam0 = np.empty((m, 3, 3))
    lam = model.F0[0] + model.F1[0]            # settled: Lambda(0) = mat_sb(0)
    dlam = np.zeros((3, 3))
    # the per-segment terms at once (the same operations, element by element, as one segment at a
    # time); the scalar functions by math, as before; only the recursion of Lambda is a loop
    r = np.asarray(model.rate[:m], dtype=float)
    rho = r * tau
    den = 1.0 + rho * rho
    F0, F1, F2 = model.F0[:m], model.F1[:m], model.F2[:m]
    r3, rho3, den3 = r[:, None, None], rho[:, None, None], den[:, None, None]
    P = (F1 - rho3 * F2) / den3
    Q = (F2 + rho3 * F1) / den3
    # d/dT: rho' = r
    dP = (-r3 * F2 * den3 - (F1 - rho3 * F2) * 2.0 * rho3 * r3) / den3 ** 2
    dQ = (r3 * F1 * den3 - (F2 + rho3 * F1) * 2.0 * rho3 * r3) / den3 ** 2
    dur = [float(d) for d in segs.duration[:m]]
    rates = r.tolist()
    tau2 = tau ** 2
    for i in range(m):
        lam0[i] = lam
        dlam0[i] = dlam
        d = dur[i]
        e = math.exp(-d / tau)
        th = rates[i] * d
        c, sn = math.cos(th), math.sin(th)
        Pi, Qi, dPi = P[i], Q[i], dP[i]
        D = lam - F0[i] - Pi
        dD = dlam - dPi
        lam = F0[i] + Pi * c + Qi * sn + D * e
        dlam = dPi * c + dQ[i] * sn + dD * e + D * (e * d / tau2)
    s = model.p_seg
    ta, tb = model.p_ta, model.p_tb
    ea = np.exp(-ta / tau)[:, None, None]
    eb = np.exp(-tb / tau)[:, None, None]
    C = model.p_C[:, None, None]
    S = model.p_S[:, None, None]
    h = model.p_h[:, None, None]
    D = lam0[s] - model.F0[s] - P[s]
    dD = dlam0[s] - dP[s]
    integ = model.F0[s] * h + P[s] * C + Q[s] * S + D * (tau * (ea - eb))
    dinteg = (dP[s] * C + dQ[s] * S + dD * (tau * (ea - eb))
              + D * ((ea - eb) + (ea * ta[:, None, None] - eb * tb[:, None, None]) / tau))
    nb = model.n_blocks
    w = model.p_w[:, None, None]
    # per block, the pieces summed in order (as np.add.at would, at a fraction of its cost)
    bins = (model.p_block[:, None] * 9 + np.arange(9)[None, :]).ravel()
    out = np.bincount(bins, weights=(w * integ).ravel(), minlength=9 * nb).reshape(nb, 3, 3)
    dout = np.bincount(bins, weights=(w * dinteg * tau).ravel(), minlength=9 * nb).reshape(nb, 3, 3)   # d/d log T
    return out, dout
