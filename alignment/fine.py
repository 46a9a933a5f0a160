"""Fine alignment: an error-state Kalman filter on zero-velocity measurements.

The IMU data is integrated by the compact strapdown of :mod:`alignment.strapdown`
from the coarse attitude; every ``block`` seconds the filter (the model of
:mod:`alignment.model`, the filterpy adapter of :mod:`alignment.kalman`) predicts over
the block with the transition built from the strapdown attitude mat_ns(t) of that block
(so it holds while the IMU turns on its gimbal and while it stands still), updates with
the computed velocity as the measurement of the velocity error (the true velocity is
zero), and feeds the estimate back (closed loop): the attitude is corrected by
exp([phi x]), the velocity by -dv, the biases are added to the compensation, the error
state is reset to zero. The covariance is not changed by the reset (first order).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from rins_cal.config import InputError
from rins_cal.earth import Site, principal_radii
from rins_cal.rotation import mat_to_quat, quat_to_mat, skew
from rins_cal.scheme import Timeline
from rins_cal.simulate import ImuData

from .attitude import hpr_covariance, hpr_from_mat, phi_between
from .coarse import CoarseResult, coarse_align
from .gimbal import gimbal_increments, rate_jumps, site_from_meta, timeline_from_meta
from .kalman import KalmanCore, feed_back_triad
from .model import STATE_NAMES, Discretiser, FilterModel, coupling, nav_matrix, systematic_index, zupt_matrix
from .strapdown import correct_attitude, quat_to_dcm, strapdown_block
from .sway import WaveModel, position_noise, wave_model_from_motion, wave_transition

__all__ = ["AlignmentResult", "align", "EIG_EVERY"]

#: updates between two full eigenvalue checks of the covariance (a Cholesky check runs at
#: every update; the eigenvalues of a 30 x 30 matrix at every update cost 0.3 s an hour)
EIG_EVERY = 60


@dataclass
class AlignmentResult:
    """The alignment's estimates, covariances and diagnostics.

    Histories have one row per filter update, at ``time`` (s from the start of the data):
    ``q_ns`` (k, 4) the estimated IMU attitude, ``sigma`` (k, 12) the 1-sigma of each
    state (order :data:`alignment.model.STATE_NAMES`), ``gyro_bias`` and ``accel_bias``
    (k, 3) the bias estimates (IMU frame, SI), ``innovation`` (k, 3) the standardised
    innovations, ``min_eig`` (k,) the smallest eigenvalue of the scaled covariance, computed
    every :data:`EIG_EVERY` updates, at the last and at any update whose covariance is not
    positive definite (checked at every update by its Cholesky factor), NaN in between.
    ``P`` (n, n) is the covariance at the end; ``snapshots`` maps a requested time to
    ``(index, P)``. ``sample_index`` (k,) is the IMU sample ending each update.
    ``gyro_matrix``, ``accel_matrix`` (3, 3) are the estimated M = K + A at the end (zero
    unless the model has the systematic states). Names of the states: ``state_names``.
    """

    time: np.ndarray
    sample_index: np.ndarray
    q_ns: np.ndarray
    sigma: np.ndarray
    gyro_bias: np.ndarray
    accel_bias: np.ndarray
    innovation: np.ndarray
    min_eig: np.ndarray
    P: np.ndarray
    mat_bs_end: np.ndarray
    coarse: CoarseResult
    model: FilterModel
    block: float
    site: Site
    snapshots: dict = field(default_factory=dict)
    state_names: tuple = STATE_NAMES
    mat_bs_start: np.ndarray = field(default_factory=lambda: np.eye(3))
    gyro_matrix: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    accel_matrix: np.ndarray = field(default_factory=lambda: np.zeros((3, 3)))
    vel_n_end: np.ndarray = field(default_factory=lambda: np.zeros(3))
    wave: WaveModel | None = None
    wave_state: np.ndarray | None = None

    @property
    def duration(self) -> float:
        return float(self.time[-1])

    @property
    def mat_ns(self) -> np.ndarray:
        """Estimated IMU attitude at the end, (3, 3)."""
        return quat_to_mat(self.q_ns[-1])

    @property
    def mat_nb(self) -> np.ndarray:
        """Estimated base (vehicle) attitude: mat_ns(end) @ mat_sb(end), the gimbal known."""
        return self.mat_ns @ self.mat_bs_end.T

    @property
    def mat_ns_start(self) -> np.ndarray:
        """The IMU attitude at the start of the data implied by the estimate:
        mat_nb @ mat_bs(0) (the vehicle is static, the gimbal known; on a swaying base the
        coarse estimate of the start attitude, see ``coarse.mat_ns0``)."""
        if self.wave is not None and self.coarse.mat_ns0 is not None:
            return self.coarse.mat_ns0
        return self.mat_nb @ self.mat_bs_start

    @property
    def cov_phi(self) -> np.ndarray:
        """Attitude error covariance (3, 3), ENU, rad^2, at the end."""
        return self.P[0:3, 0:3].copy()

    @property
    def hpr(self) -> np.ndarray:
        """Estimated (heading, pitch, roll) of the base, rad."""
        return hpr_from_mat(self.mat_nb)

    @property
    def hpr_cov(self) -> np.ndarray:
        return hpr_covariance(self.mat_nb, self.cov_phi)

    def phi_errors(self, data: ImuData) -> np.ndarray:
        """Actual attitude error phi (k, 3), ENU, rad, of each update against the truth in
        ``data`` (``q_ns``, the true attitude at the end of each sample)."""
        return phi_between(quat_to_mat(self.q_ns), quat_to_mat(data.q_ns[self.sample_index]))


def _base_rates(data, timeline, idx):
    """The base part of the IMU rate (gimbal removed), in s, at the end of each sample
    ``idx``: the sample means of samples idx and idx - 1 extrapolated, 1.5 w_k - 0.5 w_(k-1)."""
    dt = data.dt
    k = np.asarray(idx, dtype=np.int64)
    kp = np.maximum(k - 1, 0)
    w = []
    for kk in (k, kp):
        ta = kk * dt
        w.append((data.dtheta[kk] - gimbal_increments(timeline, ta, ta + dt)) / dt)
    return np.where((k > 0)[:, None], 1.5 * w[0] - 0.5 * w[1], w[0])


def align(data: ImuData, model: FilterModel, *, duration: float | None = None, block: float = 1.0,
          coarse_time: float | None = None, timeline: Timeline | None = None, site: Site | None = None,
          snapshots=(), source=None, progress=None, motion=None, coarse_method: str = "auto",
          measurement: str = "velocity", mooring_sigma: float = 0.01) -> AlignmentResult:
    """Coarse then fine alignment of the static or moored vehicle whose IMU data is ``data``.

    ``duration`` (s, default all the data) is the alignment time; ``block`` the filter
    step (s, rounded to whole samples): the strapdown integrates every sample, the filter
    predicts and updates once a block. ``coarse_time`` is the coarse window (s).
    ``timeline`` and ``site`` default to those written in the dataset. ``snapshots`` are
    times (s) at which the full covariance is kept.

    ``motion`` (a :class:`rins_cal.moored.MooredMotion`; default the dataset's
    ``meta["motion"]``) makes it a moored alignment: the coarse step is the
    inertial-frame method (window 300 s unless ``coarse_time``), and the fine filter
    takes the lever-arm velocity and the wave velocity of the motion centre into its
    measurement model (:mod:`alignment.sway`). Without motion the static alignment is
    unchanged (coarse window 60 s).

    ``measurement`` on a moored base: ``"velocity"`` (the mooring's zero mean velocity,
    default) or ``"position"`` (the mooring point's position, 1-sigma ``mooring_sigma`` m:
    the computed displacement ``Int v dt`` minus the computed lever-arm position
    ``mat_ns l_s`` measures the position error, whose state ``dp' = dv`` is added, plus
    the motion centre's wave displacement, the wave model's ``d`` states; see
    :mod:`alignment.sway`).
    """
    meta = data.meta or {}
    timeline = timeline_from_meta(meta, source) if timeline is None else timeline
    site = site_from_meta(meta, source) if site is None else site
    if not block > 0:
        raise InputError(f"the filter block must be positive, got {block} s", source=source, key="block")
    n = data.n if duration is None else int(round(duration * data.rate_hz))
    if duration is not None and not duration > 0:
        raise InputError(f"the alignment time must be positive, got {duration} s", source=source, key="duration")
    if n > data.n:
        raise InputError(f"alignment time {duration:g} s is longer than the data ({data.n / data.rate_hz:g} s)",
                         source=source, key="duration", fix=f"use at most {data.n / data.rate_hz:g} s")
    m = max(1, int(round(block * data.rate_hz)))
    if n < m:
        raise InputError(f"the data ({n / data.rate_hz:g} s) is shorter than one filter block ({m / data.rate_hz:g} s)",
                         source=source, fix="give more data or a shorter block")
    dt = data.dt
    if motion is None:
        from rins_cal.moored import motion_from_meta

        motion = motion_from_meta(meta, source)
    sway = motion is not None and not motion.is_static
    if measurement not in ("velocity", "position"):
        raise InputError(f"unknown measurement {measurement!r}", source=source, key="measurement",
                         fix="use 'velocity' (mean velocity of the mooring) or 'position' (the mooring point)")
    by_pos = measurement == "position"
    if by_pos and not sway:
        raise InputError("the mooring-position measurement needs a moored base's motion (lever arm, waves)",
                         source=source, key="measurement", fix="give the motion, or use the velocity measurement")
    if by_pos and not (mooring_sigma > 0 and math.isfinite(mooring_sigma)):
        raise InputError(f"the mooring position's sigma must be positive, got {mooring_sigma!r}", source=source,
                         key="mooring_sigma", fix="give it in metres, e.g. 0.01")
    if coarse_method == "auto":
        coarse_method = "inertial" if sway else "auto"
    if coarse_time is None:
        coarse_time = 300.0 if coarse_method == "inertial" else 60.0
    coarse = coarse_align(data, timeline, site, min(coarse_time, n * dt), source, method=coarse_method)
    if coarse.method == "inertial" and not sway and coarse_method == "auto":
        raise InputError("the base sways (its angular rate wanders by more than ten Earth rates), but the dataset "
                         "carries no base motion: a zero-velocity filter would report sigmas it cannot reach",
                         source=source, key="motion",
                         fix="give the motion (rins-cal align --motion FILE: lever arm, wave periods and amplitudes)")

    rn, re = principal_radii(site.lat, site.alt)
    n_x = model.n_states
    systematic = bool(model.systematic)
    sys_g, sys_a = systematic_index(model)
    transition = Discretiser(nav_matrix(site), model.process_density())
    w_ie = site.w_ie_n
    g_n = site.g_n
    h = zupt_matrix(n_x)
    r = np.eye(3) * model.zupt_sigma ** 2
    p0 = model.prior_covariance()
    scale = model.scale()
    wave = None
    if sway:
        wave = wave_model_from_motion(motion.with_mean(coarse.mat_nb))
        p0, scale = _sway_prior(p0, scale, wave, n_x)
        n_f = n_x + 6 + (3 if by_pos else 0)          # error, wave and (position) dp states
        r = np.eye(3) * (model.zupt_sigma ** 2
                         + 2.5 * model.gyro_arw ** 2 / dt * float(wave.lever_b @ wave.lever_b))
        ends = [min(i0 + m, n) - 1 for i0 in range(0, n, m)]
        w_base = _base_rates(data, timeline, np.array([0] + ends))
        w_base[0] = 1.5 * w_base[0] - 0.5 * _base_rates(data, timeline, np.array([1]))[0]   # at t = 0
        lever_s = np.einsum("kji,j->ki", timeline.mat_bs((np.array([0] + ends) + 1.0) * dt), wave.lever_b)
        lever_s[0] = timeline.mat_bs(0.0).T @ wave.lever_b
        wave_cache: dict = {}
        wave_key = None
        phi_full = np.zeros((n_f, n_f))
        qd_full = np.zeros((n_f, n_f))
        h_sway = np.zeros((3, n_f))
        c_ns = np.empty((3, 3))
        if by_pos:
            dp = slice(n_x + 6, n_x + 9)
            h_sway[:, n_x:n_x + 3] = np.eye(3)          # wave displacement d
            h_sway[:, dp] = np.eye(3)
            phi_full[dp, dp] = np.eye(3)
            r = np.eye(3) * mooring_sigma ** 2
            pos_cache: dict = {}
        else:
            h_sway[:, 3:6] = np.eye(3)
            h_sway[:, n_x + 3:n_x + 6] = np.eye(3)
    q = mat_to_quat(coarse.mat_ns0 if coarse.mat_ns0 is not None else coarse.mat_nb @ timeline.mat_bs(0.0))
    v = np.zeros(3)
    pos = np.zeros(3)
    if sway:
        v = _lever_velocity(q, w_base[0], lever_s[0], w_ie)
        if by_pos:
            quat_to_dcm(q, c_ns)
            pos = c_ns @ lever_s[0]                  # computed lever-arm position at the start
            p0, scale = _position_prior(p0, scale, pos, n_x)
    kf = KalmanCore(p0, scale, 3)
    m_g = np.zeros((3, 3))          # estimated K + A of the gyros and the accelerometers
    m_a = np.zeros((3, 3))
    mg_inv = np.eye(3)
    ma_inv = np.eye(3)
    gg = np.empty((2, 3, 3, 3))
    ga = np.empty((2, 3, 3, 3))
    prev = np.zeros(6)
    bg = np.zeros(3)
    ba = np.zeros(3)
    s0 = np.empty((3, 3))
    s1 = np.empty((3, 3))
    dtheta = np.ascontiguousarray(data.dtheta)
    dvel = np.ascontiguousarray(data.dv)
    jump = rate_jumps(timeline, n, data.rate_hz)

    starts = list(range(0, n - m + 1, m))
    if starts[-1] + m < n:
        starts.append(starts[-1] + m)          # a last, shorter block
    k = len(starts)
    out_t = np.empty(k)
    out_i = np.empty(k, dtype=np.int64)
    out_q = np.empty((k, 4))
    out_sig = np.empty((k, n_x))
    out_bg = np.empty((k, 3))
    out_ba = np.empty((k, 3))
    out_y = np.empty((k, 3))
    out_eig = np.empty(k)
    snap_t = sorted(float(s) for s in snapshots)
    snaps: dict = {}
    for j, i0 in enumerate(starts):
        mj = min(m, n - i0)
        T = mj * dt
        strapdown_block(dtheta, dvel, jump, i0, mj, dt, q, v, prev, bg, ba, mg_inv, ma_inv, w_ie, g_n,
                        1.0 / rn, 1.0 / re, math.tan(site.lat), s0, s1, gg, ga, pos)
        phi_t, qd = transition.block(model, T, s0, s1, gg[0], gg[1], ga[0], ga[1])
        if sway:
            key = round(T, 9)
            if key != wave_key:          # the wave blocks depend on the block length alone
                if key not in wave_cache:
                    wave_cache[key] = wave_transition(wave, T)
                phi_full[n_x:n_x + 6, n_x:n_x + 6] = wave_cache[key][0]
                qd_full[n_x:n_x + 6, n_x:n_x + 6] = wave_cache[key][1]
                wave_key = key
            phi_full[:n_x, :n_x] = phi_t
            qd_full[:n_x, :n_x] = qd
            h = h_sway.copy()              # a new array: KalmanCore caches the scaled H by identity
            if by_pos:
                if key not in pos_cache:
                    pos_cache[key] = position_noise(transition.a_nav, model.gyro_arw, model.accel_vrw, T)
                _, g1, _, g2 = transition.canonical(T)
                b0, b1 = coupling(model, s0, s1, gg[0], gg[1], ga[0], ga[1])
                phi_full[dp, 0:6] = g1[3:6]
                phi_full[dp, 6:n_x] = (g2 @ b0 / T + (b1 - b0 * (0.5 * T)))[3:6]
                q9 = pos_cache[key]
                qd_full[dp, dp] = q9[6:9, 6:9]
                qd_full[dp, 0:6] = q9[6:9, 0:6]
                qd_full[0:6, dp] = q9[0:6, 6:9]
                quat_to_dcm(q, c_ns)
                p_l = c_ns @ lever_s[j + 1]
                h[:, 0:3] = -skew(p_l)
                kf.predict(phi_full, qd_full)
                inn = kf.update(pos - p_l, h, r, zscale=mooring_sigma)
            else:
                v_l = _lever_velocity(q, w_base[j + 1] - bg, lever_s[j + 1], w_ie, c_ns)
                h[:, 0:3] = -skew(v_l)
                kf.predict(phi_full, qd_full)
                inn = kf.update(v - v_l, h, r, zscale=model.zupt_sigma)
        else:
            kf.predict(phi_t, qd)
            inn = kf.update(v, h, r, zscale=model.zupt_sigma)
        x = kf.x
        # feedback: the true attitude is exp([phi x]) times the computed one
        correct_attitude(q, x[0:3])
        v -= x[3:6]
        bg += x[6:9]
        ba += x[9:12]
        if systematic:
            feed_back_triad(m_g, x, sys_g[0], sys_g[1], sys_g[2], mg_inv)       # each (i, j) once per block
            feed_back_triad(m_a, x, sys_a[0], sys_a[1], sys_a[2], ma_inv)
        kf.reset(n_x)
        t_end = (i0 + mj) * dt
        out_t[j] = t_end
        out_i[j] = i0 + mj - 1
        out_q[j] = q
        out_sig[j] = kf.sigma(n_x)
        out_bg[j] = bg
        out_ba[j] = ba
        out_y[j] = inn.std
        out_eig[j] = kf.min_eigenvalue() if (j % EIG_EVERY == 0 or j == k - 1 or not kf.positive_definite()) \
            else np.nan
        while snap_t and t_end >= snap_t[0] - 0.5 * dt:
            snaps[snap_t.pop(0)] = (j, kf.P[:n_x, :n_x].copy())
        if progress is not None and (j % 256 == 0 or j == k - 1):
            progress(j + 1, k)
    t_end = n * dt
    return AlignmentResult(out_t, out_i, out_q, out_sig, out_bg, out_ba, out_y, out_eig, kf.P[:n_x, :n_x].copy(),
                           timeline.mat_bs(t_end), coarse, model, m * dt, site, snaps, model.state_names(),
                           timeline.mat_bs(0.0), m_g.copy(), m_a.copy(), v.copy(), wave,
                           None if wave is None else kf.x[n_x:n_x + 6].copy())


def _block_diag(a, b):
    out = np.zeros((a.shape[0] + b.shape[0],) * 2)
    out[:a.shape[0], :a.shape[0]] = a
    out[a.shape[0]:, a.shape[0]:] = b
    return out


def _lever_velocity(q, w_base_s, lever_s, w_ie, c=None):
    """mat_ns ((w_base_s - mat_sn w_ie) x l_s): the lever-arm velocity in n (``c`` (3, 3)
    a work array for mat_ns)."""
    c = np.empty((3, 3)) if c is None else c
    quat_to_dcm(q, c)
    w = w_base_s - c.T @ w_ie
    lx, ly, lz = lever_s
    return c @ np.array([w[1] * lz - w[2] * ly, w[2] * lx - w[0] * lz, w[0] * ly - w[1] * lx])


def _position_prior(p0, scale, p_l, n_x: int):
    """The prior with the position error dp appended: the computed position starts at the
    computed lever-arm position, so dp(0) = [p_L x] phi(0) - d_wave(0)."""
    n = p0.shape[0]
    p = np.zeros((n + 3, n + 3))
    p[:n, :n] = p0
    a = np.zeros((3, n))
    a[:, 0:3] = skew(p_l)
    a[:, n_x:n_x + 3] = -np.eye(3)
    p[n:, :n] = a @ p0
    p[:n, n:] = p[n:, :n].T
    p[n:, n:] = a @ p0 @ a.T
    sc = np.concatenate([scale, np.sqrt(np.maximum(np.diag(p[n:, n:]), 1e-12))])
    return p, sc


def _sway_prior(p0, scale, wave: WaveModel, n_x: int):
    """The prior with the wave states appended: the computed velocity starts as the
    lever-arm velocity alone, so dv(0) = -v_wave(0) (exactly anti-correlated)."""
    pw = wave.prior()
    p = _block_diag(p0, pw)
    sv2 = np.diag(pw)[3:6]
    p[3:6, 3:6] += np.diag(sv2)
    p[3:6, n_x + 3:n_x + 6] = -np.diag(sv2)
    p[n_x + 3:n_x + 6, 3:6] = -np.diag(sv2)
    sc = np.concatenate([scale, np.sqrt(np.maximum(np.diag(pw), 1e-12))])
    sc[3:6] = np.maximum(sc[3:6], np.sqrt(sv2))
    return p, sc
