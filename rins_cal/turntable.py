"""A real turntable or gimbal: ramped turns, encoders, axis non-orthogonality, a wobbling base.

SPEC "Realistic instrument" (turntable / gimbal). Four things the paper's ideal table lacks:

* **Ramped turns.** A turn of signed angle A at rate r with an angular-acceleration limit
  alpha is trapezoidal: accelerate for r / alpha, coast, decelerate (triangular when
  |A| < r^2 / alpha: peak rate sqrt(|A| alpha)). With a jerk limit j as well, every step of
  the acceleration becomes a ramp of t_j = alpha / j (the trapezoidal rate profile
  smoothed by a moving average of width t_j: peak rate and acceleration stay within the
  limits, the angle is unchanged, the turn lasts t_j longer). Either way the profile is a
  list of phases of constant jerk, ``theta(tau) = th0 + w0 tau + a0 tau^2 / 2 + J tau^3 / 6``
  in local time, integrated exactly from rest to rest: it reaches A (to round-off; the stop
  after it is the commanded attitude itself).
* **Encoders** (outer, inner) read the gimbal angles at the end of each sample with a zero
  offset, white noise and a resolution: whole counts of 2 pi / N (N the whole number of
  counts a revolution nearest to 2 pi / resolution), wrapped to (-pi, pi].
* **Non-orthogonality**: the inner axis, carried by the outer gimbal, leans out of the
  plane perpendicular to the outer (azimuth) axis by delta: in the outer-gimbal frame it is
  ``(cos delta, 0, sin delta)``. The IMU attitude is ``mat_bs = R(U, psi) R(u_i, phi)`` for
  gimbal angles (psi, phi), so every turn is still a rotation about a fixed base axis, but
  the stops are no longer the nominal attitudes (a 180 deg inner turn tilts by 2 delta).
* **Base motion**: :class:`TurntableBase` (tilt drift and sinusoidal wobble of the base, in
  b) implements :class:`rins_cal.motion.BaseMotion`; the simulator accepts any base motion.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .jit import numba
from .pcg import DRAW_BLOCK, fill
from .kinematics import _wobble_from_channels
from .motion import BaseState
from .rotation import AXES, axis_rotation

__all__ = ["Turntable", "TurnProfile", "turn_profile", "TurntableBase", "gimbal_angles_of",
           "apply_gimbal_geometry", "encoder_kernel"]


@dataclass(frozen=True)
class Turntable:
    """Turntable / gimbal limits and readout, SI. ``accel = 0``: instantaneous constant-rate
    turns (the paper's table); ``jerk = 0``: no jerk limit. ``encoder``: record the encoder
    channel; ``encoder_resolution`` 0 means unquantised."""

    accel: float = 0.0                       # rad/s^2
    jerk: float = 0.0                        # rad/s^3
    encoder: bool = False
    encoder_resolution: float = 0.0          # rad (rounded to a whole number of counts a turn)
    encoder_noise: float = 0.0               # rad, 1-sigma
    encoder_offset: tuple = (0.0, 0.0)       # rad, (outer, inner)
    nonorthogonality: float = 0.0            # rad

    def __post_init__(self):
        for name in ("accel", "jerk", "encoder_resolution", "encoder_noise"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"turntable {name} must be finite and >= 0, got {v}")
        if self.jerk > 0 and self.accel <= 0:
            raise ValueError("a jerk limit needs an acceleration limit")
        if not all(math.isfinite(v) for v in (*self.encoder_offset, self.nonorthogonality)):
            raise ValueError("turntable encoder offset and non-orthogonality must be finite")
        if abs(self.nonorthogonality) >= 0.1:
            raise ValueError(f"non-orthogonality {self.nonorthogonality} rad is not a small angle")

    @property
    def encoder_counts(self) -> int:
        """Counts a revolution (0: unquantised)."""
        return int(round(2 * math.pi / self.encoder_resolution)) if self.encoder_resolution > 0 else 0

    @property
    def ramped(self) -> bool:
        return self.accel > 0

    @property
    def ideal(self) -> bool:
        return self == Turntable()

    def profile(self, angle: float, rate: float) -> "TurnProfile":
        return turn_profile(angle, rate, self.accel, self.jerk)

    def to_dict(self) -> dict:
        return {"accel": self.accel, "jerk": self.jerk, "encoder": self.encoder,
                "encoder_resolution": self.encoder_resolution, "encoder_noise": self.encoder_noise,
                "encoder_offset": list(self.encoder_offset), "nonorthogonality": self.nonorthogonality}


@dataclass(frozen=True)
class TurnProfile:
    """Phases of constant jerk: start offsets ``t`` (s, from the turn start), and per phase
    ``coef`` = (theta0, w0, a0 / 2, J / 6) so that theta(tau) = sum coef[i] tau^i. A timeline
    segment lasts ``segment_duration`` (rounded to the nanosecond like every segment)."""

    t: np.ndarray
    coef: np.ndarray
    duration: float
    angle: float

    @property
    def segment_duration(self) -> float:
        return round(self.duration, 9)

    def angle_at(self, tau):
        """theta(tau), clamped to 0 before and ``angle`` after the turn (scalar or array)."""
        tau = np.asarray(tau, dtype=float)
        i = np.clip(np.searchsorted(self.t, tau, side="right") - 1, 0, len(self.t) - 1)
        x = np.clip(tau, 0.0, self.duration) - self.t[i]
        c = self.coef[i]
        out = c[..., 0] + x * (c[..., 1] + x * (c[..., 2] + x * c[..., 3]))
        return np.where(tau >= self.duration, self.angle, out)

    def rate_at(self, tau):
        tau = np.asarray(tau, dtype=float)
        i = np.clip(np.searchsorted(self.t, tau, side="right") - 1, 0, len(self.t) - 1)
        x = np.clip(tau, 0.0, self.duration) - self.t[i]
        c = self.coef[i]
        out = c[..., 1] + x * (2 * c[..., 2] + 3 * x * c[..., 3])
        return np.where((tau < 0) | (tau >= self.duration), 0.0, out)


def turn_profile(angle: float, rate: float, accel: float = 0.0, jerk: float = 0.0) -> TurnProfile:
    """The rate profile of a turn of signed ``angle`` (rad) at ``rate`` (> 0, rad/s) under the
    limits ``accel`` (rad/s^2, 0: none) and ``jerk`` (rad/s^3, 0: none); see the module doc."""
    if not (rate > 0 and math.isfinite(rate) and math.isfinite(angle) and angle != 0):
        raise ValueError(f"a turn needs a non-zero finite angle and a positive rate, got {angle}, {rate}")
    a = abs(angle)
    sign = math.copysign(1.0, angle)
    if accel <= 0:
        return TurnProfile(np.zeros(1), np.array([[0.0, sign * rate, 0.0, 0.0]]), round(a / rate, 9), angle)
    ta = rate / accel
    if a * accel < rate * rate:           # triangular: the rate limit is never reached
        ta = math.sqrt(a / accel)
        tc = 0.0
    else:
        tc = a / rate - ta
    # steps of the acceleration (time, signed size in units of accel)
    edges = [(0.0, 1.0), (ta, -1.0), (ta + tc, -1.0), (2 * ta + tc, 1.0)]
    if jerk > 0:
        tj = accel / jerk
        bps = sorted({e for e, _ in edges} | {e + tj for e, _ in edges})
        # merge breakpoints closer than a nanosecond (round-off of equal sums)
        merged = [bps[0]]
        for b in bps[1:]:
            if b - merged[-1] > 1e-9:
                merged.append(b)
        bps = merged
        jerks = []
        for lo, hi in zip(bps[:-1], bps[1:]):
            mid = 0.5 * (lo + hi)
            jerks.append(sum(s * accel / tj for e, s in edges if e <= mid < e + tj))
        accs = [0.0] * len(jerks)
    else:
        bps = [0.0, ta, ta + tc, 2 * ta + tc]
        if tc == 0.0:
            bps = [0.0, ta, 2 * ta]
        accs = [accel, 0.0, -accel] if tc > 0 else [accel, -accel]
        jerks = [0.0] * len(accs)
    t0 = np.array(bps[:-1])
    coef = np.zeros((len(t0), 4))
    th = w = 0.0
    acc = accs[0]
    for i, (lo, hi) in enumerate(zip(bps[:-1], bps[1:])):
        if jerk <= 0:
            acc = accs[i]
        j = jerks[i]
        coef[i] = (th, w, acc / 2.0, j / 6.0)
        d = hi - lo
        th += w * d + acc * d * d / 2.0 + j * d ** 3 / 6.0
        w += acc * d + j * d * d / 2.0
        acc += j * d
    return TurnProfile(t0, sign * coef, float(bps[-1]), angle)


# ---------------------------------------------------------------------------- gimbal geometry

def gimbal_angles_of(mat_bs) -> tuple[float, float]:
    """(psi, phi) with mat_bs = R(U, psi) R(x, phi), or ``ValueError`` if the IMU x axis is not
    horizontal (not an attitude of the outer/inner gimbal layout)."""
    m = np.asarray(mat_bs, dtype=float)
    if abs(m[2, 0]) > 1e-9:
        raise ValueError("the IMU x axis is not horizontal: not an attitude of the outer/inner gimbals")
    psi = math.atan2(m[1, 0], m[0, 0])
    rest = axis_rotation(AXES["U"], -psi) @ m
    return psi, math.atan2(rest[2, 1], rest[1, 1])


def apply_gimbal_geometry(timeline, turntable: Turntable):
    """Give ``timeline`` its gimbal angles (``gimbal0`` (n_seg, 2) at each segment start,
    ``gimbal_axis`` (n_seg,): 0 outer, 1 inner, -1 stop) and, with a non-orthogonal inner
    axis, the true turn axes and attitudes (the stop labels stay the nominal ones).
    ``ValueError`` names the first turn no gimbal of the layout makes."""
    n = len(timeline)
    g0 = np.zeros((n, 2))
    gax = np.full(n, -1, dtype=np.int8)
    gsign = np.zeros(n)
    psi, phi = gimbal_angles_of(timeline.mat_bs0[0])
    up = AXES["U"]
    delta = turntable.nonorthogonality
    u_i0 = np.array([math.cos(delta), 0.0, math.sin(delta)])
    axes = timeline.axis_b.copy()
    mats = timeline.mat_bs0.copy()
    for s in range(n):
        g0[s] = (psi, phi)
        if delta != 0.0:
            rot_o = axis_rotation(up, psi)
            mats[s] = rot_o @ axis_rotation(u_i0, phi)
        if not timeline.kind[s]:
            continue
        a = timeline.axis_b[s]
        ang = timeline.rate[s] * timeline.duration[s] if timeline.profile_index is None else \
            timeline.profiles[timeline.profile_index[s]].angle
        x_b = timeline.mat_bs0[s][:, 0]
        if abs(a @ up) > 1 - 1e-9:
            gax[s] = 0
            gsign[s] = float(np.sign(a @ up))
            psi = math.remainder(psi + ang * gsign[s], 2 * math.pi)
        elif abs(a @ x_b) > 1 - 1e-9:
            gax[s] = 1
            sgn = gsign[s] = float(np.sign(a @ x_b))
            if delta != 0.0:
                axes[s] = axis_rotation(up, psi) @ u_i0 * sgn
            phi = math.remainder(phi + ang * sgn, 2 * math.pi)
        else:
            raise ValueError(f"segment {s} (t = {timeline.t0[s]:g} s) turns about {np.round(a, 6)} in the base frame, "
                             f"which neither gimbal can (outer: U, inner: the IMU x axis {np.round(x_b, 6)})")
    timeline.gimbal0 = g0
    timeline.gimbal_axis = gax
    timeline.gimbal_sign = gsign
    if delta != 0.0:
        timeline.axis_b = axes
        timeline.mat_bs0 = mats
    return timeline


@numba.njit(cache=True, nogil=True)
def encoder_kernel(k0, dt, t0s, g0, gax, gsign, prof_idx, ph_start, ph_n, ph_t, ph_c, prof_dur, prof_angle, rates,
                   offset, noise, rng, resolution, counts, out, seg_state):
    """Encoder readings (outer, inner) at the end of samples k0 .. k0+m-1 into ``out`` (m, 2):
    angle + offset + noise, rounded to whole counts of ``resolution`` = 2 pi / ``counts`` and
    wrapped to (-pi, pi] (or, unquantised, wrapped).

    A block of :data:`DRAW_BLOCK` samples at a time, in two passes while it is in cache: the
    angles plus offset and noise, run by run of samples in one segment (a stop's angles are
    its segment's constants, a constant-rate turn's ``rate tau``: loops without branches);
    then the counts of the whole block, ``floor(v / resolution + 0.5)`` modulo N (a loop the
    compiler vectorises: the division four at a time costs less than a multiplication with
    an exact fallback near each rounding boundary, one at a time)."""
    nseg = t0s.shape[0]
    seg = seg_state[0]
    two_pi = 2.0 * math.pi
    # the noise drawn a block at a time, in the order the samples take it (outer, inner for
    # each sample: the same numbers as a draw per reading; a generator call in the loop
    # costs more than the draw)
    nblk = DRAW_BLOCK               # readings a block of the noise draws covers
    z = np.zeros(2 * nblk)
    m = out.shape[0]
    n_c = float(counts)
    half_n = 0.5 * n_c
    off0 = offset[0]
    off1 = offset[1]
    flat = out.reshape(2 * m)                 # (m, 2) C-contiguous: reading i of sample i // 2
    for j0 in range(0, m, nblk):
        nz = min(nblk, m - j0)
        if noise > 0.0:
            fill(rng, True, z, 2 * nz)
        j = j0
        while j < j0 + nz:
            tb = (k0 + j + 1) * dt
            while seg + 1 < nseg and t0s[seg + 1] <= tb:
                seg += 1
            # the run of this block's samples in segment seg (each sample's end before the next segment)
            t_next = t0s[seg + 1] if seg + 1 < nseg else 1e300
            r = j + 1
            while r < j0 + nz and (k0 + r + 1) * dt < t_next:
                r += 1
            a0 = g0[seg, 0] + off0
            a1 = g0[seg, 1] + off1
            ax = gax[seg]
            p = prof_idx[seg]
            if ax < 0:
                for jj in range(j, r):
                    out[jj, 0] = a0
                    out[jj, 1] = a1
            elif p < 0:
                ts = t0s[seg]
                rate = rates[seg]
                sg = gsign[seg]
                ga = g0[seg, ax]
                oa = offset[ax]
                for jj in range(j, r):
                    th = rate * ((k0 + jj + 1) * dt - ts)
                    out[jj, 0] = a0
                    out[jj, 1] = a1
                    out[jj, ax] = (ga + th * sg) + oa
            else:
                ts = t0s[seg]
                for jj in range(j, r):
                    tau = (k0 + jj + 1) * dt - ts
                    if tau >= prof_dur[p]:
                        th = prof_angle[p]
                    else:
                        i = ph_start[p]
                        last = ph_start[p] + ph_n[p] - 1
                        while i < last and ph_t[i + 1] <= tau:
                            i += 1
                        x = tau - ph_t[i]
                        th = ph_c[i, 0] + x * (ph_c[i, 1] + x * (ph_c[i, 2] + x * ph_c[i, 3]))
                    out[jj, 0] = a0
                    out[jj, 1] = a1
                    out[jj, ax] = (g0[seg, ax] + th * gsign[seg]) + offset[ax]
            j = r
        # the block's readings as one run from index 0 (a loop the compiler vectorises: an index
        # that could be negative would need numba's wraparound, which it does not)
        blk = flat[2 * j0:2 * (j0 + nz)]
        if noise > 0.0:
            for i in range(2 * nz):
                blk[i] += noise * z[i]
        if resolution > 0.0:
            # the count modulo N in [0, N) (for a count in [-N, 0) the same bits as cnt + N, for
            # one in [0, N) cnt itself), then in (-N/2, N/2]
            for i in range(2 * nz):
                cnt = np.floor(blk[i] / resolution + 0.5)
                cnt = cnt - n_c * np.floor(cnt / n_c)
                blk[i] = (cnt - n_c if cnt > half_n else cnt) * resolution
        else:
            for i in range(2 * nz):
                v = blk[i]
                v = v - two_pi * math.floor((v + math.pi) / two_pi)
                if v <= -math.pi:
                    v += two_pi
                blk[i] = v
    seg_state[0] = seg


# ---------------------------------------------------------------------------- base

@dataclass
class TurntableBase:
    """A turntable base that tilts slowly and wobbles (SPEC: arcseconds, in b).

    The base attitude is ``mat_nb(t) = mat_nb0 R(x, e1) R(y, e2) R(z, e3)`` with the angles
    ``e_i(t) = drift_i t + sum_k amp_ik sin(2 pi freq_ik t + phase_ik)`` (rad; ``drift``
    (3,) rad/s, ``amp``, ``freq`` Hz, ``phase`` rad each ``(3,)`` or ``(3, K)`` for K
    sinusoids per axis). The centre does not translate; ``lever_b`` is the IMU centre's
    offset from the axis of the wobble (m, in b). Rates and angular accelerations are the
    exact derivatives (``state`` also fills ``dw_nb_b``).
    """

    mat_nb0: np.ndarray = field(default_factory=lambda: np.eye(3))
    drift: np.ndarray = field(default_factory=lambda: np.zeros(3))
    amp: np.ndarray = field(default_factory=lambda: np.zeros((3, 1)))
    freq: np.ndarray = field(default_factory=lambda: np.zeros((3, 1)))
    phase: np.ndarray = field(default_factory=lambda: np.zeros((3, 1)))
    lever_b: np.ndarray = field(default_factory=lambda: np.zeros(3))

    def __post_init__(self):
        self.mat_nb0 = np.asarray(self.mat_nb0, dtype=float)
        self.drift = np.asarray(self.drift, dtype=float).reshape(3)
        self.amp = np.asarray(self.amp, dtype=float).reshape(3, -1)
        self.freq = np.broadcast_to(np.asarray(self.freq, dtype=float).reshape(3, -1), self.amp.shape).copy()
        self.phase = np.broadcast_to(np.asarray(self.phase, dtype=float).reshape(3, -1), self.amp.shape).copy()
        self.lever_b = np.asarray(self.lever_b, dtype=float).reshape(3)
        for name in ("drift", "amp", "freq", "phase", "lever_b"):
            if not np.all(np.isfinite(getattr(self, name))):
                raise ValueError(f"base {name} must be finite")
        if np.any(self.freq < 0):
            raise ValueError("base wobble frequencies must be >= 0")

    @property
    def still(self) -> bool:
        return not (np.any(self.drift) or np.any(self.amp))

    def state(self, t) -> BaseState:
        t = np.atleast_1d(np.asarray(t, dtype=float))
        n = len(t)
        mat = np.empty((n, 3, 3))
        w = np.empty((n, 3))
        dw = np.empty((n, 3))
        _base_kernel(t, self.mat_nb0, self.drift, self.amp, 2 * math.pi * self.freq, self.phase, mat, w, dw)
        z = np.zeros((n, 3))
        return BaseState(t, mat, w, z, z.copy(), z.copy(), dw)

    def to_dict(self) -> dict:
        return {"kind": "turntable", "drift": self.drift.tolist(), "amp": self.amp.tolist(),
                "freq": self.freq.tolist(), "phase": self.phase.tolist(), "lever_b": self.lever_b.tolist(),
                "mat_nb0": self.mat_nb0.tolist()}


@numba.njit(cache=True, nogil=True)
def _base_kernel(t, mat0, drift, amp, omega, phase, mat, w, dw):
    """Attitude R0 Rx(e1) Ry(e2) Rz(e3), rate w = Rz^T (Ry^T e1' x + e2' y) + e3' z in b,
    and its derivative, at each time: the angles by a sine per sinusoid (the simulator's
    kernel carries phasors instead; the two are compared in ``tests/test_moored.py``), the
    formulas :func:`rins_cal.kinematics._wobble_from_channels`."""
    k = amp.shape[1]
    ch = np.zeros((3, 3))
    sc = np.zeros((3, 2))
    for n in range(t.shape[0]):
        tt = t[n]
        for i in range(3):
            ch[i, 0] = drift[i] * tt
            ch[i, 1] = drift[i]
            ch[i, 2] = 0.0
            for q in range(k):
                arg = omega[i, q] * tt + phase[i, q]
                s = math.sin(arg)
                c = math.cos(arg)
                ch[i, 0] += amp[i, q] * s
                ch[i, 1] += amp[i, q] * omega[i, q] * c
                ch[i, 2] -= amp[i, q] * omega[i, q] ** 2 * s
            sc[i, 0] = math.sin(ch[i, 0])
            sc[i, 1] = math.cos(ch[i, 0])
        _wobble_from_channels(ch, sc, mat0, n, mat, w, dw)
