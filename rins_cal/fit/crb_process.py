"""Cramer-Rao bound of a calibration with the sensor and base processes as noise.

The bound of :mod:`rins_cal.fit.crb` counts white noise only. Real data also hold bias
instability, rate random walk, quantisation and a wobbling base; the estimator carries them
as states of its graph (:mod:`rins_cal.fit.states`). This bound is computed on a separate
path, from the **exact Gaussian likelihood of the block sums**:

* the mean of every block sum as a function of the fit's coordinates comes from the
  *simulator* (central differences with the noise and processes off,
  :func:`rins_cal.fit.crb.sample_jacobian`, summed over the fit's blocks), not from the
  estimator's block model;
* the covariance of the block sums is built in closed form from the truth's process
  parameters, with no states and no discretisation:

  - white noise: ``ARW^2 dt n`` and ``VRW^2 dt n`` for a block of ``n`` samples;
  - first-order Gauss-Markov bias (``sigma``, ``tau``), per axis:
    ``Cov(Int_I b, Int_J b) = sigma^2 Int_I Int_J exp(-|t - s| / tau)`` (closed form);
  - rate random walk ``K`` (from zero at the start; the constant bias takes its start
    value): ``K^2 Int_I Int_J min(t, s)``;
  - quantisation with the remainder carried: a block sum is the true sum plus
    ``r_end - r_start``, remainders independent of variance ``q^2 / 12``;
  - base wobble, a Gauss-Markov rotation ``delta`` of the base (per base axis): the gyro
    block sum gets ``M_i (delta(t_end) - delta(t_start))``, the accelerometer block sum
    ``M_i [f_b x] Int_I delta dt`` (``M_i`` the mean IMU attitude in the base over the
    block, from the truth; exact in the stops, the turns last seconds).

The Fisher information is ``J^T C^-1 J`` plus the priors of the nuisance coordinates and
the base attitude: the bound of the block sums, the statistics the fit uses. Its inverse
is compared with the fit's reported covariance (``tests/test_fit_crb_process.py``).
"""
from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from ..procedure import Procedure, simulate_procedure
from ..rotation import quat_to_mat, skew
from ..sensors import ErrorTable, SensorErrors
from .crb import CramerRao, sample_jacobian
from .estimate import FitOptions
from .stats import reduce_dataset

__all__ = ["Processes", "process_cramer_rao", "block_covariance", "gm_interval_cov"]


@dataclass(frozen=True)
class Processes:
    """The noise of the data: densities (scalars or per axis), processes, quanta (scalars or per
    axis; a quantum ``q`` has the rounding variance ``q^2 / 12``), base wobble (sigma rad, tau s)."""

    gyro_arw: float
    accel_vrw: float
    gyro_gm: tuple = (0.0, 1.0)
    accel_gm: tuple = (0.0, 1.0)
    gyro_rrw: float = 0.0
    accel_rrw: float = 0.0
    gyro_quantum: float = 0.0
    accel_quantum: float = 0.0
    wobble: tuple = (0.0, 1.0)

    @classmethod
    def of(cls, errors: SensorErrors, wobble=(0.0, 1.0)) -> "Processes":
        return cls(errors.gyro_arw, errors.accel_vrw, (errors.gyro_bi_sigma, errors.gyro_bi_tau),
                   (errors.accel_bi_sigma, errors.accel_bi_tau), errors.gyro_rrw, errors.accel_rrw,
                   errors.gyro_quantum, errors.accel_quantum, tuple(wobble))


def gm_interval_cov(a, b, tau) -> np.ndarray:
    """``Int_[a_i, b_i] Int_[a_j, b_j] exp(-|t - s| / tau) ds dt`` for disjoint (or equal)
    intervals, (B, B)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    A, Bm = a[:, None], b[:, None]
    C, D = a[None, :], b[None, :]
    e = lambda x: np.exp(-np.abs(x) / tau)           # noqa: E731
    # |t - s| integrated over two disjoint intervals; for i == j the self term
    off = tau * tau * (e(C - Bm) - e(D - Bm) - e(C - A) + e(D - A))
    off = np.where(A <= C, off, off.T)
    h = b - a
    diag = 2.0 * tau * (h - tau * (1.0 - np.exp(-h / tau)))
    out = off.copy()
    np.fill_diagonal(out, diag)
    return out


def _gm_point_interval(t, a, b, tau) -> np.ndarray:
    """``Int_[a_j, b_j] exp(-|t_i - s| / tau) ds`` for points t not inside the intervals' interiors."""
    T, A, Bm = np.asarray(t, float)[:, None], np.asarray(a, float)[None, :], np.asarray(b, float)[None, :]
    after = tau * (np.exp(-(T - Bm) / tau) - np.exp(-(T - A) / tau))      # t >= b
    before = tau * (np.exp(-(A - T) / tau) - np.exp(-(Bm - T) / tau))     # t <= a
    return np.where(T >= Bm - 1e-12, after, before)


def _rw_interval_cov(a, b) -> np.ndarray:
    """``Int_I Int_J min(t, s)`` for disjoint or equal intervals."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    first = 0.5 * (b ** 2 - a ** 2)           # Int_I t dt
    h = b - a
    lo = np.where(a[:, None] <= a[None, :], first[:, None] * h[None, :], first[None, :] * h[:, None])
    diag = (b ** 3 - a ** 3) / 3.0 - a ** 2 * h
    out = lo.copy()
    np.fill_diagonal(out, diag)
    return out


def axis_covariances(t_lo, t_hi, count, dt, proc: Processes) -> list:
    """Covariance (B, B) of the block sums of each sensor axis (gyro x, y, z, accel x, y, z)
    from the white noise, the Gauss-Markov and random-walk biases and the quantisation
    (everything but the base wobble, which couples the axes)."""
    B = len(t_lo)
    D = np.zeros((B, B + 1))
    D[np.arange(B), np.arange(B)] = -1.0
    D[np.arange(B), np.arange(B) + 1] = 1.0
    out = []
    for white, gm, rrw, q in ((proc.gyro_arw, proc.gyro_gm, proc.gyro_rrw, proc.gyro_quantum),
                              (proc.accel_vrw, proc.accel_gm, proc.accel_rrw, proc.accel_quantum)):
        common = np.zeros((B, B))
        if gm[0] > 0:
            common += gm[0] ** 2 * gm_interval_cov(t_lo, t_hi, gm[1])
        if rrw > 0:
            common += rrw ** 2 * _rw_interval_cov(t_lo, t_hi)
        white = np.broadcast_to(np.asarray(white, dtype=float), (3,))
        q = np.broadcast_to(np.asarray(q, dtype=float), (3,))
        for i in range(3):
            c = common + np.diag(white[i] ** 2 * dt * count)
            if q[i] > 0:
                c = c + q[i] ** 2 / 12.0 * (D @ D.T)
            out.append(c)
    return out


def wobble_functionals(t_lo, t_hi, sigma, tau) -> tuple[np.ndarray, np.ndarray]:
    """Covariances of one axis of a Gauss-Markov base rotation: of its block integrals (B, B)
    and of its values at the block edges (B + 1, B + 1), and between them (B + 1, B)."""
    edges = np.append(t_lo, t_hi[-1])
    k_int = sigma * sigma * gm_interval_cov(t_lo, t_hi, tau)
    k_cross = sigma * sigma * _gm_point_interval(edges, t_lo, t_hi, tau)
    k_edge = sigma * sigma * np.exp(-np.abs(edges[:, None] - edges[None, :]) / tau)
    return k_int, k_edge, k_cross


def block_covariance(t_lo, t_hi, count, dt, proc: Processes, mean_sb=None, f_b=None) -> np.ndarray:
    """Covariance (6B, 6B) of the block sums [gyro xyz, accel xyz] block by block."""
    B = len(t_lo)
    C = np.zeros((6 * B, 6 * B))
    for j, c in enumerate(axis_covariances(t_lo, t_hi, count, dt, proc)):
        C[j::6, j::6] = c
    s_w, tau_w = proc.wobble
    if s_w > 0:
        # functionals of one axis of delta: block integrals (B), then edge values (B + 1)
        k_int, k_edge, k_cross = wobble_functionals(t_lo, t_hi, s_w, tau_w)
        K = np.block([[k_int, k_cross.T], [k_cross, k_edge]])
        T = np.zeros((6 * B, 3 * (2 * B + 1)))           # block sums <- functionals (axis-major)
        sk = skew(np.asarray(f_b, float))
        for i in range(B):
            M = mean_sb[i]
            for ax in range(3):
                cols = ax * (2 * B + 1)
                T[6 * i:6 * i + 3, cols + B + i + 1] += M[:, ax]
                T[6 * i:6 * i + 3, cols + B + i] -= M[:, ax]
                T[6 * i + 3:6 * i + 6, cols + i] += (M @ sk)[:, ax]
        C += T @ np.kron(np.eye(3), K) @ T.T
    return C


def process_cramer_rao(scenario, procedure: Procedure, errors: SensorErrors, model: str, *,
                       prior: ErrorTable | None = None, options: FitOptions | None = None,
                       processes: Processes | None = None, estimate_tau: bool | None = None,
                       block_time: float | None = None) -> CramerRao:
    """CRB of the coordinates of ``model`` from the block sums of ``procedure`` simulated with
    ``scenario`` (its site, rate and turntable; its time stamps are left out) for the truth
    ``errors``, with the noise of ``processes`` (default: the truth's own densities and
    processes, no wobble)."""
    options = options or FitOptions()
    proc = processes or Processes.of(errors)
    inst = getattr(scenario, "instrument", None)
    if inst is not None and inst.timing is not None:
        scenario = scenario.with_(instrument=replace(inst, timing=None))
    clean = replace(errors, gyro_arw=0.0, accel_vrw=0.0, gyro_bi_sigma=0.0, accel_bi_sigma=0.0, gyro_rrw=0.0,
                    accel_rrw=0.0, gyro_quantum=0.0, accel_quantum=0.0)
    d = simulate_procedure(scenario, procedure, clean, field_n=scenario.field_n())
    st = reduce_dataset(d, block_time=block_time or options.block_time)
    starts = st.start

    def to_blocks(y):
        return np.add.reduceat(y, starts, axis=0)

    sj = sample_jacobian(scenario, procedure, errors, model, prior=prior, options=options,
                         estimate_tau=estimate_tau, reduce=to_blocks)
    B = len(starts)
    J = sj.J.reshape(6 * B, -1)
    mat_nb = np.asarray(scenario.mat_nb, dtype=float)
    mat_sb = np.transpose(quat_to_mat(d.q_ns), (0, 2, 1)) @ mat_nb
    mean_sb = np.add.reduceat(mat_sb, starts, axis=0) / st.count[:, None, None]
    g = float(d.meta["truth"]["g"])
    f_b = mat_nb.T @ np.array([0.0, 0.0, g])
    C = block_covariance(st.t_lo, st.t_hi, st.count.astype(float), d.dt, proc, mean_sb, f_b)
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):      # BLAS threads are slower on a shared machine
        import scipy.linalg as sla          # here: the bias-model choice imports this module, not scipy.linalg

        cf = sla.cho_factor(C)
        fisher = J.T @ sla.cho_solve(cf, J) + np.diag(sj.prior_info)
    return CramerRao(sj.names, np.linalg.inv(fisher), sj.p)
