"""Time-varying errors as states of the calibration graph.

Each is a linear-Gaussian process sampled on the blocks of :mod:`rins_cal.fit.stats`, so it
enters the block factors of :mod:`rins_cal.fit.estimate` with a constant Jacobian and its
dynamics are linear ``JacobianFactor``s (wrapped in ``LinearContainerFactor`` for the
nonlinear graph). Every state is scaled by its own sigma (unit prior), like the other
coordinates of the fit.

* **Bias instability** (gyro ``B(i)``, accelerometer ``C(i)``, one 3-vector per block):
  first-order Gauss-Markov ``b' = -b / tau_c + w`` of stationary sigma ``s``, piecewise
  constant over a block (the block sum gets ``h_i b_i``); between block midpoints
  ``b_(i+1) = phi b_i + w``, ``phi = exp(-dt / tau_c)``, ``var w = s^2 (1 - phi^2)``, so the
  chain is exactly the process sampled at the midpoints. A block of 5 min against a
  correlation time of an hour: the variance of the block mean differs from the point value
  by ``h / (3 tau_c)`` (3 %). It adds to the constant (turn-on) bias, which the fit estimates.
* **Quantisation remainder** (gyro ``Q(k)``, accelerometer ``P(k)`` at the block edges
  ``k = 0 .. B``): counted increments carry the remainder, so a block sum is the true sum
  ``+ r_(k+1) - r_k``; the remainders are independent with the variance
  ``q^2 / 12`` that :func:`rins_cal.fit.stats.noise_from_block_lengths` found. Adjacent
  blocks share an edge: modelled exactly, not as extra white noise.
* **Base wobble** (``T(k)`` at the block edges, rotation of the base about E, N, U, the same
  right perturbation as the base attitude ``R0``): Gauss-Markov between edges. The
  accelerometers see the tilt through the mean of the two edges (``dF / d delta``; the error
  of that trapezoid rule on the Gauss-Markov tilt is in the accelerometer blocks' covariance,
  :func:`rins_cal.fit.estimate.wobble_within_blocks`), the gyros see its rate: the block sum
  gets ``mean(mat_sb) (delta_(k+1) - delta_k)``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B as KB
from gtsam.symbol_shorthand import C as KC
from gtsam.symbol_shorthand import P as KP
from gtsam.symbol_shorthand import Q as KQ
from gtsam.symbol_shorthand import T as KT

from ..config import InputError

__all__ = ["ProcessStates", "process_parameters"]

BIAS_MODELS = ("constant", "gm", "auto")


def process_parameters(table, options) -> dict:
    """(sigma, tau) of each process: the fit's options first, then the prior table's fields
    (``gyro_bi_sigma``, ``gyro_bi_tau``, ... where the table has them); sigma 0 = absent."""
    out = {}
    for name, opt_s, opt_t, tab_s, tab_t in (
            ("gyro", options.gyro_instability, options.gyro_correlation, "gyro_bi_sigma", "gyro_bi_tau"),
            ("accel", options.accel_instability, options.accel_correlation, "accel_bi_sigma", "accel_bi_tau"),
            ("wobble", options.base_wobble, options.wobble_correlation, "base_wobble", "base_wobble_tau")):
        sig = opt_s if opt_s is not None else float(getattr(table, tab_s, 0.0) or 0.0)
        tau = opt_t if opt_t is not None else float(getattr(table, tab_t, 0.0) or 0.0)
        if sig and sig > 0 and not (tau and tau > 0):
            tau = 3600.0 if name != "wobble" else 600.0
        out[name] = (float(sig or 0.0), float(tau or 0.0))
    return out


@dataclass
class ProcessStates:
    n_blocks: int
    mid: np.ndarray             # (B,) block midpoints, s
    edges: np.ndarray           # (B + 1,) block edge times, s
    gyro_gm: tuple | None       # (sigma, tau)
    accel_gm: tuple | None
    wobble: tuple | None
    quant_gyro: np.ndarray | None    # (3,) rms remainder
    quant_accel: np.ndarray | None
    _terms: dict | None = None

    @classmethod
    def build(cls, st, table, options) -> "ProcessStates":
        mode = options.bias_model
        if mode not in BIAS_MODELS:
            raise InputError(f"bias model {mode!r} unknown", key="--bias-model", fix=f"use one of {', '.join(BIAS_MODELS)}")
        par = process_parameters(table, options)
        gg = par["gyro"] if par["gyro"][0] > 0 else None
        ga = par["accel"] if par["accel"][0] > 0 else None
        if mode == "constant":
            gg = ga = None
        elif mode == "gm" and gg is None and ga is None:
            raise InputError("--bias-model gm needs the bias instability (sigma and correlation time)",
                             key="--bias-model", fix="give --gyro-instability / --accel-instability, or a prior "
                                                     "table with gyro_bi_sigma")
        wob = par["wobble"] if par["wobble"][0] > 0 else None
        qg = st.quant_gyro if st.quant_gyro is not None and np.any(st.quant_gyro > 0) else None
        qa = st.quant_accel if st.quant_accel is not None and np.any(st.quant_accel > 0) else None
        lo, hi = st.t_lo, st.t_hi
        return cls(len(lo), 0.5 * (lo + hi), np.append(lo, hi[-1]), gg, ga, wob, qg, qa)

    @property
    def any(self) -> bool:
        return any(x is not None for x in (self.gyro_gm, self.accel_gm, self.wobble, self.quant_gyro,
                                           self.quant_accel))

    def describe(self) -> list[str]:
        from .. import units
        out = []
        if self.gyro_gm:
            out.append(f"gyro bias instability: Gauss-Markov states per block, sigma "
                       f"{self.gyro_gm[0] / units.DEG_PER_H:.3g} deg/h, correlation {self.gyro_gm[1] / units.HOUR:.3g} h")
        if self.accel_gm:
            out.append(f"accelerometer bias instability: Gauss-Markov states per block, sigma "
                       f"{self.accel_gm[0] / units.UG:.3g} ug, correlation {self.accel_gm[1] / units.HOUR:.3g} h")
        if self.wobble:
            out.append(f"base wobble: Gauss-Markov rotation states at the block edges, sigma "
                       f"{self.wobble[0] / units.ARCSEC:.3g} arcsec, correlation {self.wobble[1]:.3g} s")
        if self.quant_gyro is not None:
            out.append("gyro quantisation: remainder states at the block edges, rms "
                       + ", ".join(f"{x / units.ARCSEC:.3g}" for x in self.quant_gyro) + " arcsec")
        if self.quant_accel is not None:
            out.append("accelerometer quantisation: remainder states at the block edges, rms "
                       + ", ".join(f"{x:.3g}" for x in self.quant_accel) + " m/s")
        return out

    # ------------------------------------------------------------------ block terms
    def _build_terms(self, pb):
        st = pb.model.stats
        B = self.n_blocks
        h = pb.model.h
        gyro = [[] for _ in range(B)]
        accel = [[] for _ in range(B)]
        for i in range(B):
            wg, wa = pb.wg[i], pb.wa[i]
            if self.gyro_gm:
                gyro[i].append((KB(i), np.diag(wg * h[i] * self.gyro_gm[0])))
            if self.accel_gm:
                accel[i].append((KC(i), np.diag(wa * h[i] * self.accel_gm[0])))
            if self.quant_gyro is not None:
                a = np.diag(wg * self.quant_gyro)
                gyro[i] += [(KQ(i), -a), (KQ(i + 1), a)]
            if self.quant_accel is not None:
                a = np.diag(wa * self.quant_accel)
                accel[i] += [(KP(i), -a), (KP(i + 1), a)]
        if self.wobble:
            s = self.wobble[0]
            mean_sb = pb.model.Phi / np.maximum(h, 1e-12)[:, None, None]
            jd = pb.accel_res(np.zeros(pb.na), pb.nominal.T)[2].reshape(B, 3, 3)
            for i in range(B):
                a = pb.wg[i][:, None] * mean_sb[i] * s
                gyro[i] += [(KT(i), -a), (KT(i + 1), a)]
                accel[i] += [(KT(i), 0.5 * s * jd[i]), (KT(i + 1), 0.5 * s * jd[i])]
        del st
        self._terms = {"gyro": gyro, "accel": accel}

    def block_terms(self, pb, sensor: str, i: int) -> list:
        if self._terms is None:
            self._build_terms(pb)
        return self._terms[sensor][i]

    def contribution(self, pb, sensor: str, values) -> np.ndarray:
        out = np.zeros((self.n_blocks, 3))
        for i in range(self.n_blocks):
            for k, A in self.block_terms(pb, sensor, i):
                out[i] += A @ values.atVector(k)
        return out

    # ------------------------------------------------------------------ graph
    def keys(self) -> list:
        B = self.n_blocks
        out = []
        if self.gyro_gm:
            out += [KB(i) for i in range(B)]
        if self.accel_gm:
            out += [KC(i) for i in range(B)]
        if self.quant_gyro is not None:
            out += [KQ(k) for k in range(B + 1)]
        if self.quant_accel is not None:
            out += [KP(k) for k in range(B + 1)]
        if self.wobble:
            out += [KT(k) for k in range(B + 1)]
        return out

    def insert_initial(self, values: gtsam.Values) -> None:
        for k in self.keys():
            if not values.exists(k):
                values.insert(k, np.zeros(3))

    def add_process_factors(self, g: gtsam.NonlinearFactorGraph) -> None:
        unit = gtsam.noiseModel.Unit.Create(3)

        def chain(key, times, tau):
            g.add(gtsam.PriorFactorVector(key(0), np.zeros(3), unit))     # stationary
            for i in range(len(times) - 1):
                phi = math.exp(-(times[i + 1] - times[i]) / tau)
                w = math.sqrt(max(1.0 - phi * phi, 1e-12))
                jf = gtsam.JacobianFactor(key(i), -phi / w * np.eye(3), key(i + 1), np.eye(3) / w, np.zeros(3), unit)
                zero = gtsam.Values()          # the linearisation point of this factor's keys only
                zero.insert(key(i), np.zeros(3))
                zero.insert(key(i + 1), np.zeros(3))
                g.add(gtsam.LinearContainerFactor(jf, zero))

        if self.gyro_gm:
            chain(KB, self.mid, self.gyro_gm[1])
        if self.accel_gm:
            chain(KC, self.mid, self.accel_gm[1])
        if self.wobble:
            chain(KT, self.edges, self.wobble[1])
        for on, key in ((self.quant_gyro, KQ), (self.quant_accel, KP)):
            if on is not None:
                for k in range(self.n_blocks + 1):
                    g.add(gtsam.PriorFactorVector(key(k), np.zeros(3), unit))
