"""Stochastic processes of the realistic instrument in the linear engine, exact per piece.

**Bias instability and rate random walk** (:class:`rins_cal.sources.Process` kinds
``"gauss-markov"``, ``"random-walk"``): per sensor triad b_s' = -b_s/tau + w (isotropic:
the same sigma and tau on the three axes, independent). The error model sees
b_n = mat_ns(t) b_s. In a piece turning about the n-axis a at rate r,
mat_ns' = r [a x] mat_ns, so

    b_n' = (r [a x] - I / tau) b_n + mat_ns w,

and mat_ns w is again isotropic white noise of the same density: the augmented state
[x; b_n] is linear and time-invariant in every piece, and its covariance is discretised
exactly (one matrix exponential per distinct (rate, axis, length), Van Loan form of
:func:`.discrete.noise_step`, which also gives the exact integral of the mean square).
phi' gets -b_n (gyro), dv' gets +b_n (E, N; accelerometer). A Gauss-Markov bias starts
stationary (P(0) = sigma^2 I), a rate random walk at zero (its turn-on value is the
constant bias). Density of w: 2 sigma^2 / tau (Gauss-Markov), K^2 (random walk).

**Quantisation** (``"quantisation"``, quantum q, sample interval dt): the increments are
counted in quanta with the remainder carried, so the *accumulated* error of the summed
increments, e_s(t), stays within one quantum: the attitude (gyro) or velocity (accel)
error it causes is bounded, not a random walk. Model: e_s uniform, variance q^2/12,
independent from sample to sample: a dithered RLG (the dither randomises the remainder
every sample), the simulator's ``gyro_quantiser = "dithered"`` (agreement through the nonlinear
strapdown: ``tests/test_processes.py``; the quantiser's turn-on phase, a constant offset of the
first increment, is an initial attitude error of q/sqrt(12) an axis that this row leaves to
``init_att``). **Not** modelled: an undithered counter at rest, where an axis with
(almost) no rate keeps its remainder frozen through a whole stop and gets a fresh one in
each turn, a stop-long tilt error of up to one quantum; that is larger than this model
(docs/realistic-instrument.md measures it with the simulator's pulse counting). Writing
the error states relative to the
bounded part (psi = phi + u, u = mat_ns e_s, for the gyro; chi = dv - u for the
accelerometer) the model is exact and the bounded part drops out of the position; what
is left forces the shifted states with white noise of density q^2 dt / 12 through

    gyro:   G_g = -F[:, phi] + E_phi [w x],        accel:  G_a = F[:, dv] - E_dv [w x]

(w = r a the gimbal rate in n): for the gyro mainly -f x u on dv (a tilt jitter of one
quantum, integrated: a velocity random walk of g q sqrt(dt/12)), for the accelerometer
the position itself (a position random walk of q sqrt(dt/12)). These are the "what the
row shows" of the budget: tiny against the white noise of a navigation-grade unit.
"""
from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass

import numpy as np

from ..rotation import skew
from ..sources import Process
from .discrete import noise_step
from .model import N_STATE

__all__ = ["ProcessModel", "ProcessCovariance"]


def _kernels():
    """The compiled recursions, imported at their first use (as in :mod:`.engine`)."""
    from . import _kernels as k
    return k


_K_GYRO = 1e-3         # b_n = _K_GYRO z (rad/s): keeps the entries of F of one order


@dataclass
class ProcessCovariance:
    t: np.ndarray
    var_north: np.ndarray
    var_east: np.ndarray
    mean_square: float

    @property
    def trms(self) -> float:
        return math.sqrt(max(self.mean_square, 0.0))


class ProcessModel:
    """The augmented error model of a set of processes on an engine's pieces."""

    def __init__(self, engine, procs: tuple[Process, ...]):
        self.engine = engine
        self.procs = tuple(procs)
        mdl = engine.model
        self.dt = engine.scenario.dt
        self.k_accel = 1e-3 * mdl.v0       # b_n = k_accel z (m/s^2): dv~' = 1e-3 z
        blocks = []
        n = N_STATE
        for p in self.procs:
            if p.kind in ("gauss-markov", "random-walk"):
                if p.sensor not in ("gyro", "accel"):
                    raise ValueError(f"unknown sensor {p.sensor!r}")
                if p.kind == "gauss-markov" and not p.tau > 0:
                    raise ValueError(f"a Gauss-Markov correlation time must be positive, got {p.tau!r}")
                blocks.append((p, n))
                n += 3
            elif p.kind != "quantisation":
                raise ValueError(f"unknown process kind {p.kind!r}")
        self.blocks = blocks
        self.n = n
        # the piece types that share dynamics: (rate, n-axis, length)
        key = np.round(np.column_stack([engine._type_rate, engine._type_axis, engine._type_h]) * 1e9)
        _, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
        self._type_key = inv.ravel()
        self._first = first
        self.piece_step = self._type_key[engine._typ].astype(np.int64)
        self._steps = None
        p0 = np.zeros((n, n))
        for p, i in blocks:
            if p.kind == "gauss-markov":
                k = _K_GYRO if p.sensor == "gyro" else self.k_accel
                p0[i:i + 3, i:i + 3] = np.eye(3) * (p.sigma / k) ** 2
        self.p0 = p0
        self._out_steps = None

    def steps(self) -> dict:
        """The exact step of each distinct piece dynamics (rate, n-axis, length), stacked:
        ``phi``, ``qd``, ``wxx``, ``sqrt_qd`` (k, n, n), ``c0`` (k,); one matrix exponential
        each (computed when first asked for: not needed when the output steps are stored)."""
        if self._steps is None:
            eng = self.engine
            st = [self._step(eng._type_rate[i], eng._type_axis[i], eng._type_h[i]) for i in self._first]
            self._steps = {f: np.array([getattr(s, f) for s in st]) for f in ("phi", "qd", "wxx", "c0", "sqrt_qd")}
        return self._steps

    phi = property(lambda self: self.steps()["phi"])
    qd = property(lambda self: self.steps()["qd"])
    wxx = property(lambda self: self.steps()["wxx"])
    c0 = property(lambda self: self.steps()["c0"])
    sqrt_qd = property(lambda self: self.steps()["sqrt_qd"])

    @property
    def name(self) -> str:
        """A name of the processes (their kinds and values, exactly) for the engine's store."""
        return "process-" + hashlib.sha256(repr(self.procs).encode()).hexdigest()[:20]

    def _step(self, rate, axis_n, h):

        mdl = self.engine.model
        n = self.n
        f = np.zeros((n, n))
        f[:N_STATE, :N_STATE] = mdl.F
        q = np.zeros((n, n))
        w = rate * np.asarray(axis_n, dtype=float)
        rot = skew(w)
        for p, i in self.blocks:
            s = slice(i, i + 3)
            if p.sensor == "gyro":
                f[0:3, s] = -_K_GYRO * np.eye(3)
                k = _K_GYRO
            else:
                f[3:5, s] = (self.k_accel / mdl.v0) * np.eye(3)[0:2]
                k = self.k_accel
            f[s, s] = rot - (np.eye(3) / p.tau if p.kind == "gauss-markov" else 0.0)
            dens = 2.0 * p.sigma ** 2 / p.tau if p.kind == "gauss-markov" else p.sigma ** 2
            q[s, s] = np.eye(3) * dens / k ** 2
        inv_scale = 1.0 / mdl.scale
        for p in self.procs:
            if p.kind != "quantisation":
                continue
            g = np.zeros((N_STATE, 3))
            if p.sensor == "gyro":
                g -= mdl.F_phys[:, 0:3]
                g[0:3] += rot
            else:
                g += mdl.F_phys[:, 3:5] @ np.eye(3)[0:2]
                g[3:5] -= rot[0:2]
            g = g * inv_scale[:, None]
            q[:N_STATE, :N_STATE] += (p.sigma ** 2 * self.dt / 12.0) * (g @ g.T)
        c = np.zeros((2, n))
        c[:, :N_STATE] = mdl.C
        return noise_step(f, q, c, h)

    def covariance(self) -> ProcessCovariance:
        eng = self.engine
        m = len(eng.t)

        def compute():
            phi, _, qd, wxx, c0, idx = self._output_steps()
            var = np.zeros((m, 2))
            total = _kernels().process_covariance(phi, qd, wxx, c0, idx, self.p0, np.arange(m, dtype=np.int64),
                                                  eng.model.C[:, 5:7].diagonal().copy(), var)
            return {"var": var, "total": np.array(total)}

        a = eng._stored(self.name + "-covariance", {"var": (m, 2), "total": ()}, compute)
        r0 = eng.model.r0
        var, total = a["var"], float(a["total"])
        return ProcessCovariance(eng.t, var[:, 0] * r0 ** 2, var[:, 1] * r0 ** 2, total * r0 ** 2 / eng.duration)

    def _output_steps(self):
        """Each output interval's exact transition, noise and Gramian, the pieces between
        two output times composed (Phi = Phi2 Phi1, Qd = Phi2 Qd1 Phi2^T + Qd2,
        W = W1 + Phi1^T W2 Phi1, c0 = c01 + c02 + tr(W2 Qd1)); one per distinct sequence of
        pieces. (phi, sqrt qd, qd, wxx, c0, interval -> index)."""
        if self._out_steps is None:
            n, m = self.n, len(self.engine.t)
            shapes = {"phi": (None, n, n), "root": (None, n, n), "qd": (None, n, n), "wxx": (None, n, n),
                      "c0": (None,), "idx": (m - 1,)}
            a = self.engine._stored(self.name + "-output-steps", shapes, self._compose_output_steps)
            self._out_steps = tuple(a[k] for k in shapes)
        return self._out_steps

    def _compose_output_steps(self) -> dict:
        """The output steps of :meth:`_output_steps`, composed from the piece steps."""
        out = np.asarray(self.engine._out, dtype=np.int64)
        seqs = [tuple(self.piece_step[a:b]) for a, b in zip(out[:-1], out[1:])]
        uniq: dict = {}
        idx = np.array([uniq.setdefault(q, len(uniq)) for q in seqs], dtype=np.int64)
        acc = [[], [], [], [], []]
        st = self.steps()
        s_phi, s_qd, s_wxx, s_c0 = st["phi"], st["qd"], st["wxx"], st["c0"]
        for q in uniq:
            ph = np.eye(self.n)
            qd = np.zeros((self.n, self.n))
            w = np.zeros((self.n, self.n))
            c0 = 0.0
            for k in q:
                c0 += s_c0[k] + float(np.sum(s_wxx[k] * qd))
                w = w + ph.T @ s_wxx[k] @ ph
                ph = s_phi[k] @ ph
                qd = s_phi[k] @ qd @ s_phi[k].T + s_qd[k]
            qd = 0.5 * (qd + qd.T)
            lam, vec = np.linalg.eigh(qd)
            for lst, v in zip(acc, (ph, vec * np.sqrt(np.clip(lam, 0.0, None))[None, :], qd,
                                    0.5 * (w + w.T), c0)):
                lst.append(v)
        return dict(zip(("phi", "root", "qd", "wxx", "c0", "idx"), [np.array(a) for a in acc] + [idx]))

    def paths(self, rngs) -> np.ndarray:
        """Sampled (runs, 2, m) north and east errors at the output times, exact in
        distribution at the output nodes; each run's numbers come from its own generator."""
        eng = self.engine
        phi, root, _, _, _, idx = self._output_steps()
        m = len(eng.t)
        lam, vec = np.linalg.eigh(self.p0)
        root0 = vec * np.sqrt(np.clip(lam, 0.0, None))[None, :]
        res = np.empty((len(rngs), 2, m))
        z = np.empty((m, self.n))
        every = np.arange(m, dtype=np.int64)
        for r, g in enumerate(rngs):
            g.standard_normal(out=z)
            ne = np.empty((m, 2))
            _kernels().process_paths(phi, root, idx, root0, z, every, ne)
            res[r] = ne.T
        mdl = eng.model
        res[:, 0] *= mdl.rn
        res[:, 1] *= mdl.re
        return res
