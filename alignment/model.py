"""The fine-alignment error model (what the estimator believes) and its discretisation.

Error state, SI. The first 12 elements are always there (:data:`STATE_SLICES`)::

    phi  (0:3)   attitude error, ENU, computed mat_ns_c = (I - [phi x]) mat_ns   rad
    dv   (3:6)   velocity error, ENU                                             m/s
    eps  (6:9)   gyro bias left after compensation, IMU frame s                  rad/s
    nab  (9:12)  accelerometer bias left after compensation, IMU frame s         m/s^2

and, when the model asks for them (:attr:`FilterModel.systematic`), the systematic terms
that a turning IMU makes observable, in the order of ``rins_cal.sensors.PARAM_BLOCKS``:
gyro scale factor (3), gyro misalignment (6, ``sensors.OFFDIAG`` order), accelerometer
scale factor (3), accelerometer misalignment (6) — the residual of M = K + A in
``w~ = (I + M) w + b``.

Continuous dynamics of a static IMU at a known site (SPEC phi-angle model):

    phi' = -[w_ie x] phi + F_pv dv - mat_ns(t) (eps + dM_g w_s(t)) - mat_ns(t) n_g
    dv'  =  [f_n x] phi - [2 w_ie x] dv + mat_ns(t) (nab + dM_a f_s(t)) + mat_ns(t) n_a
    parameters' = n_eps, n_nab for the biases (a random walk if set), 0 for the rest

with f_n = (0, 0, g), F_pv the transport-rate coupling dw_en / d dv (Schuler), n_g, n_a
white with densities ARW and VRW, w_s and f_s the IMU's angular rate (Earth plus gimbal)
and specific force. The 6x6 navigation block A is constant on a static site; only the
coupling B(t) of the parameters varies, because the IMU turns: the column of a bias is
(-mat_ns, 0) or (0, mat_ns), that of the (i, j) entry of dM_g is -mat_ns[:, i] w_j(t)
(and of dM_a, mat_ns[:, i] f_j(t)). The position error is not a state: the site is known,
and the zero-velocity updates keep the computed position from moving.

Discretisation over a block of length T (van Loan, ``scipy.linalg.expm``): with
B_k = Int (T - tau)^k B(tau) dtau (the strapdown sums them),

    Phi_np = Int e^{A (T - tau)} B(tau) dtau = G1 B_0 / T + A (B_1 - B_0 T / 2) + O(|A|^2 T^2 dB),

exact for a constant B (a stop), first order in |A| T for the turn inside the block,
G1 = Int_0^T e^{A s} ds. The white noises are isotropic, so mat_ns n_g has density
ARW^2 I in any attitude and the process noise of (phi, dv) does not depend on the turn.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from functools import lru_cache

import numpy as np
from scipy.linalg import expm

from rins_cal.jit import numba
from rins_cal import units
from rins_cal.earth import Site, principal_radii
from rins_cal.rotation import skew
from rins_cal.sensors import OFFDIAG, ErrorTable

__all__ = ["FilterModel", "STATE_NAMES", "STATE_SLICES", "N_STATES", "SYSTEMATIC_BLOCKS", "nav_matrix",
           "discretise", "Discretiser", "zupt_matrix", "coupling", "param_pairs", "systematic_index"]

#: size and layout of the always-present states
N_STATES = 12
STATE_SLICES = {"phi": slice(0, 3), "dv": slice(3, 6), "gyro_bias": slice(6, 9), "accel_bias": slice(9, 12)}
STATE_NAMES = ("phi_E", "phi_N", "phi_U", "dv_E", "dv_N", "dv_U",
               "eps_x", "eps_y", "eps_z", "nab_x", "nab_y", "nab_z")
#: the optional systematic blocks: name -> (FilterModel prior field, size)
SYSTEMATIC_BLOCKS = {"gyro_scale": 3, "gyro_misalign": 6, "accel_scale": 3, "accel_misalign": 6}
_XYZ = "xyz"
#: field magnitude for folding a magnetic sensitivity into a bias prior (the Earth's is 0.25-0.65 G)
_NOMINAL_FIELD = 0.5 * units.GAUSS


def param_pairs(block: str) -> list[tuple[int, int]]:
    """(row i, column j) of the matrix entry each state of ``block`` is."""
    return [(i, i) for i in range(3)] if block.endswith("scale") else list(OFFDIAG)


@dataclass(frozen=True)
class FilterModel:
    """What the alignment filter believes about the IMU (SI units).

    ``gyro_bias`` and ``accel_bias`` are the 1-sigma priors of the constant biases per
    axis; ``gyro_arw`` (rad/sqrt(s)) and ``accel_vrw`` (m/s/sqrt(s)) the white-noise
    densities; ``init_tilt`` and ``init_heading`` the 1-sigma of the attitude error left by
    the coarse alignment. The defaults are deliberately wide: the coarse estimate is made
    from the same data, its error is correlated with the biases (the same gyrocompass
    equation), and a tight prior would count that information twice and pull the
    unobservable combinations (tilt against horizontal accelerometer bias, heading against
    east gyro drift) toward zero. ``zupt_sigma`` is the 1-sigma of a zero-velocity
    measurement (vehicle sway; a floor for a perfectly still simulation).
    ``gyro_scale``, ``gyro_misalign``, ``accel_scale``, ``accel_misalign`` (1-sigma,
    dimensionless) add those states when positive (see the module docstring);
    ``gyro_bias_rw``/``accel_bias_rw`` (per sqrt(s)) let the biases wander.
    """

    gyro_bias: float
    accel_bias: float
    gyro_arw: float
    accel_vrw: float
    init_tilt: float = 1.0 * units.MRAD
    init_heading: float = 10.0 * units.MRAD
    zupt_sigma: float = 1e-5
    gyro_bias_rw: float = 0.0
    accel_bias_rw: float = 0.0
    gyro_scale: float = 0.0
    gyro_misalign: float = 0.0
    accel_scale: float = 0.0
    accel_misalign: float = 0.0

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"filter model: {k} must be a finite non-negative number, got {v!r}")
        for k in ("init_tilt", "init_heading", "zupt_sigma"):
            if not getattr(self, k) > 0:
                raise ValueError(f"filter model: {k} must be positive")

    @classmethod
    def from_table(cls, table: ErrorTable, *, systematic: bool = False, fold: bool = False,
                   **overrides) -> "FilterModel":
        """The biases and noise densities of an error table (a scenario's ``[errors]``).

        ``systematic``: its scale factors and misalignments become states. ``fold``: the
        table's other terms are given to the states that absorb them, so that the filter's
        sigma covers them — without the systematic states the scale factors and
        misalignments of a still IMU are constant biases (times gravity, 10 arcsec is 48 ug;
        times the Earth rate, negligible), and so are the thermal-gradient and magnetic terms
        (``thermal`` on the gyro whose cathode is along gravity, a third of its variance per
        axis on average, and ``magnetic`` times a 0.5 G field); with them, a turning
        IMU moves the thermal term with its 3 h lag, modelled as a gyro-bias random walk of
        density thermal^2 / T_th."""
        kw = dict(gyro_bias=table.gyro_bias, accel_bias=table.accel_bias, gyro_arw=table.gyro_arw,
                  accel_vrw=table.accel_vrw)
        if systematic:
            kw.update(gyro_scale=table.gyro_scale, gyro_misalign=table.gyro_misalign,
                      accel_scale=table.accel_scale, accel_misalign=table.accel_misalign)
        if fold:
            mag = table.magnetic * _NOMINAL_FIELD
            if systematic:
                kw["gyro_bias"] = math.hypot(table.gyro_bias, mag)
                if table.thermal > 0 and table.thermal_tau > 0:
                    kw["gyro_bias_rw"] = table.thermal / math.sqrt(table.thermal_tau)
                    kw["gyro_bias"] = math.sqrt(kw["gyro_bias"] ** 2 + table.thermal ** 2)
            else:
                w = 7.292115e-5 * math.hypot(table.gyro_scale, table.gyro_misalign)
                # a cathode along gravity carries the whole thermal term, one gyro in three on average
                kw["gyro_bias"] = math.sqrt(table.gyro_bias ** 2 + table.thermal ** 2 / 3 + mag ** 2 + w ** 2)
                g = units.G0
                kw["accel_bias"] = math.sqrt(table.accel_bias ** 2 + (table.accel_scale * g) ** 2
                                             + (table.accel_misalign * g) ** 2)
        kw.update(overrides)
        return cls(**kw)

    def to_dict(self) -> dict:
        return asdict(self)

    # ------------------------------------------------------------ layout
    @property
    def systematic(self) -> tuple[str, ...]:
        """The systematic blocks that are states (those with a positive prior)."""
        return tuple(b for b in SYSTEMATIC_BLOCKS if getattr(self, b) > 0)

    def layout(self) -> dict[str, slice]:
        """Slices of every block of the state, :data:`STATE_SLICES` first."""
        out = dict(STATE_SLICES)
        k = N_STATES
        for b in self.systematic:
            out[b] = slice(k, k + SYSTEMATIC_BLOCKS[b])
            k += SYSTEMATIC_BLOCKS[b]
        return out

    @property
    def n_states(self) -> int:
        return N_STATES + sum(SYSTEMATIC_BLOCKS[b] for b in self.systematic)

    def state_names(self) -> tuple[str, ...]:
        names = list(STATE_NAMES)
        for b in self.systematic:
            tag = {"gyro_scale": "Kg", "gyro_misalign": "Ag", "accel_scale": "Ka", "accel_misalign": "Aa"}[b]
            names += [f"{tag}_{_XYZ[i]}{_XYZ[j]}" for i, j in param_pairs(b)]
        return tuple(names)

    def _sigmas(self) -> np.ndarray:
        d = [self.init_tilt] * 2 + [self.init_heading] + [self.zupt_sigma] * 3 + [self.gyro_bias] * 3 + \
            [self.accel_bias] * 3
        for b in self.systematic:
            d += [getattr(self, b)] * SYSTEMATIC_BLOCKS[b]
        return np.array(d)

    def prior_covariance(self) -> np.ndarray:
        """P0, diagonal; the velocity starts exactly at zero on a static vehicle, so its prior
        is the zero-velocity measurement sigma."""
        return np.diag(self._sigmas() ** 2)

    def scale(self) -> np.ndarray:
        """Typical magnitude of each state, to condition the filter's arithmetic."""
        floor = np.array([1e-6] * 6 + [1e-3 * units.DEG_PER_H] * 3 + [1.0 * units.UG] * 3
                         + [1e-7] * (self.n_states - N_STATES))
        return np.maximum(self._sigmas(), floor)

    def process_density(self) -> np.ndarray:
        """Diagonal of the continuous process noise density Qc (n_states,)."""
        return np.concatenate([[self.gyro_arw ** 2] * 3, [self.accel_vrw ** 2] * 3,
                               [self.gyro_bias_rw ** 2] * 3, [self.accel_bias_rw ** 2] * 3,
                               np.zeros(self.n_states - N_STATES)])


def nav_matrix(site: Site) -> np.ndarray:
    """Constant 6x6 block A of (phi, dv) for a static IMU at ``site``."""
    rn, re = principal_radii(site.lat, site.alt)
    w = site.w_ie_n
    f_n = -site.g_n
    a = np.zeros((6, 6))
    a[0:3, 0:3] = -skew(w)
    a[0, 4] = -1.0 / rn
    a[1, 3] = 1.0 / re
    a[2, 3] = math.tan(site.lat) / re
    a[3:6, 0:3] = skew(f_n)
    a[3:6, 3:6] = -skew(2.0 * w)
    return a


def coupling(model: FilterModel, s0, s1, gg0=None, gg1=None, ga0=None, ga1=None):
    """B_0 and B_1 (6, n_states - 6) of a block from the strapdown sums: ``s0``, ``s1``
    (3, 3) = Int mat_ns, Int (T - tau) mat_ns; ``gg0[i, j]`` (3, 3, 3) = Int mat_ns[:, i]
    w_j dt and ``ga0`` the same with f_j (``*1`` with the weight T - tau)."""
    np_ = model.n_states - 6
    b0 = np.zeros((6, np_))
    b1 = np.zeros((6, np_))
    b0[0:3, 0:3], b1[0:3, 0:3] = -s0, -s1
    b0[3:6, 3:6], b1[3:6, 3:6] = s0, s1
    (cg, ig, jg), (ca, ia, ja) = systematic_index(model)
    if len(cg):
        b0[0:3, cg - 6] = -gg0[ig, jg].T
        b1[0:3, cg - 6] = -gg1[ig, jg].T
    if len(ca):
        b0[3:6, ca - 6] = ga0[ia, ja].T
        b1[3:6, ca - 6] = ga1[ia, ja].T
    return b0, b1


@lru_cache(maxsize=64)
def systematic_index(model: FilterModel):
    """((columns, i, j) of the gyro systematic states, the same of the accelerometer's):
    state ``columns[k]`` is the (i[k], j[k]) entry of M_g (or M_a)."""
    lay = model.layout()
    out = {True: ([], [], []), False: ([], [], [])}
    for blk in model.systematic:
        c, i, j = out[blk.startswith("gyro")]
        for k, (ii, jj) in enumerate(param_pairs(blk)):
            c.append(lay[blk].start + k)
            i.append(ii)
            j.append(jj)
    return tuple(tuple(np.array(v, dtype=np.int64) for v in out[g]) for g in (True, False))


class Discretiser:
    """Phi and Qd over a block, from van Loan exponentials computed once per block length.

    The canonical system F = [[A, I6], [0, 0]] with Qc = diag(q_nav, q_bias) gives, by one
    van Loan exponential, e^{A T}, G1(T) = Int_0^T e^{A s} ds and the navigation noise
    Q_nn = Int e^{A s} Q_nav e^{A^T s} ds + Int G1 Q_b G1^T ds, the latter valid in any
    attitude because the bias noises are isotropic per sensor triad (B Q_b B^T = Q_b);
    a second exponential gives G2 = Int_0^T G1(s) ds. Each block then only multiplies by
    its own B_0, B_1: Phi_np = G1 B_0 / T + A (B_1 - B_0 T / 2) and
    Q_np = G2 B_0 Q_p / T + (B_0 T / 2 - B_1) Q_p (the second term: a bias random walk
    while turning, to leading order), Q_pp = Q_p T. Without a bias random walk (the
    default) Qd is exact for any attitude history.
    """

    def __init__(self, a_nav: np.ndarray, qc: np.ndarray):
        self.a_nav = np.asarray(a_nav, dtype=float)
        self.qc = np.asarray(qc, dtype=float)
        self.n = len(self.qc)
        self._cache: dict = {}
        self._index: tuple = (None, None)          # (model, systematic_index(model)) of the last block

    def canonical(self, T: float):
        """(e^{A T}, G1(T), Q_nn, G2(T)) by van Loan."""
        key = round(T, 9)
        if key not in self._cache:
            a = self.a_nav
            f = np.zeros((12, 12))
            f[0:6, 0:6] = a
            f[0:6, 6:12] = np.eye(6)
            m = np.zeros((24, 24))
            m[:12, :12] = -f * T
            m[:12, 12:] = np.diag(self.qc[:12]) * T
            m[12:, 12:] = f.T * T
            e = expm(m)
            phi = e[12:, 12:].T
            qd = phi @ e[:12, 12:]
            q_nn = 0.5 * (qd[0:6, 0:6] + qd[0:6, 0:6].T)
            m2 = np.zeros((18, 18))
            m2[0:6, 0:6] = a * T
            m2[0:6, 6:12] = np.eye(6) * T
            m2[6:12, 12:18] = np.eye(6) * T
            g2 = np.ascontiguousarray(expm(m2)[0:6, 12:18])
            self._cache[key] = (phi[0:6, 0:6].copy(), phi[0:6, 6:12].copy(), q_nn, g2)
        return self._cache[key]

    def __call__(self, b0: np.ndarray, b1: np.ndarray, T: float):
        """Transition Phi and process noise Qd (n, n) over a block of length ``T`` with the
        parameter couplings ``b0``, ``b1`` (6, n - 6) of :func:`coupling`."""
        e_at, g1, q_nn, g2 = self.canonical(T)
        n = self.n
        qp = self.qc[6:]
        phi = np.eye(n)
        phi[0:6, 0:6] = e_at
        phi[0:6, 6:] = g1 @ b0 / T + self.a_nav @ (b1 - b0 * (0.5 * T))
        qd = np.zeros((n, n))
        qd[0:6, 0:6] = q_nn
        if np.any(qp):
            q_np = (g2 @ b0 / T + (b0 * (0.5 * T) - b1)) * qp[None, :]
            qd[0:6, 6:] = q_np
            qd[6:, 0:6] = q_np.T
            qd[6:, 6:] = np.diag(qp * T)
        return phi, qd


    def block(self, model: FilterModel, T: float, s0, s1, gg0, gg1, ga0, ga1):
        """:func:`coupling` then ``self(b0, b1, T)`` in one compiled call (the filter's
        per-block path; equal to the two Python steps to round-off, ``tests/test_moored.py``)."""
        e_at, g1, q_nn, g2 = self.canonical(T)
        if self._index[0] is not model:          # the model held: its identity is the key
            self._index = (model, systematic_index(model))
        (cg, ig, jg), (ca, ia, ja) = self._index[1]
        return _block_transition(e_at, g1, q_nn, g2, self.a_nav, np.ascontiguousarray(self.qc[6:]), float(T),
                                 s0, s1, gg0, gg1, ga0, ga1, cg, ig, jg, ca, ia, ja)


@numba.njit(cache=True)
def _block_transition(e_at, g1, q_nn, g2, a_nav, qp, T, s0, s1, gg0, gg1, ga0, ga1, cg, ig, jg, ca, ia, ja):
    n_p = len(qp)
    n = n_p + 6
    b0 = np.zeros((6, n_p))
    b1 = np.zeros((6, n_p))
    for r in range(3):
        for c in range(3):
            b0[r, c] = -s0[r, c]
            b1[r, c] = -s1[r, c]
            b0[3 + r, 3 + c] = s0[r, c]
            b1[3 + r, 3 + c] = s1[r, c]
    for k in range(len(cg)):
        for r in range(3):
            b0[r, cg[k] - 6] = -gg0[ig[k], jg[k], r]
            b1[r, cg[k] - 6] = -gg1[ig[k], jg[k], r]
    for k in range(len(ca)):
        for r in range(3):
            b0[3 + r, ca[k] - 6] = ga0[ia[k], ja[k], r]
            b1[3 + r, ca[k] - 6] = ga1[ia[k], ja[k], r]
    phi = np.eye(n)
    phi[0:6, 0:6] = e_at
    phi[0:6, 6:] = g1 @ b0 / T + a_nav @ (b1 - b0 * (0.5 * T))
    qd = np.zeros((n, n))
    qd[0:6, 0:6] = q_nn
    if np.any(qp != 0.0):
        q_np = (g2 @ b0 / T + (b0 * (0.5 * T) - b1))
        for c in range(n_p):
            for r in range(6):
                q_np[r, c] *= qp[c]
        qd[0:6, 6:] = q_np
        qd[6:, 0:6] = q_np.T
        for c in range(n_p):
            qd[6 + c, 6 + c] = qp[c] * T
    return phi, qd


def discretise(a_nav: np.ndarray, b0: np.ndarray, b1: np.ndarray, T: float, qc: np.ndarray):
    """Direct van Loan of F = [[A, B_0 / T], [0, 0]] plus the first-order turn correction:
    the textbook reference for :class:`Discretiser` (one expm per call)."""
    n = len(qc)
    f = np.zeros((n, n))
    f[0:6, 0:6] = a_nav
    f[0:6, 6:] = b0 / T
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -f * T
    m[:n, n:] = np.diag(qc) * T
    m[n:, n:] = f.T * T
    e = expm(m)
    phi = e[n:, n:].T
    qd = phi @ e[:n, n:]
    qd = 0.5 * (qd + qd.T)
    phi[0:6, 6:] += a_nav @ (b1 - b0 * (0.5 * T))
    return phi, qd


def zupt_matrix(n_states: int = N_STATES) -> np.ndarray:
    """H (3, n) of the zero-velocity measurement z = v_c - 0 = dv."""
    h = np.zeros((3, n_states))
    h[:, 3:6] = np.eye(3)
    return h
