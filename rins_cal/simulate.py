"""IMU simulator: angular and velocity increments of the turning IMU on a static vehicle.

Sample k covers ``[k dt, (k+1) dt]``. The ideal increments are exact integrals of the
true angular rate and specific force in the instantaneous IMU frame:

    dtheta_k = Int (mat_sn(t) w_ie_n + w_bs_s) dt,     dv_k = Int mat_sn(t) f_n dt,

with f_n = -g_n (static), evaluated in closed form within each turn (about a fixed
base axis the rotation is ``R(a, r t)``, whose integral is elementary; inside a turn the
cosine and sine of the turn angle advance by the angle-addition recurrence, re-seeded from
libm every :data:`TURN_RESEED` samples, which keeps the increments within a few 1e-16 of the
exact closed form over long runs, :func:`_turn_phase`). Every error of
:class:`rins_cal.sensors.SensorErrors` is applied to them (SPEC model); the thermal
lag state is integrated exactly in stops and to O(dt^2/T_th) in turns. The thermal
state starts settled in the start attitude (``tau(0) = u_g,s(0)``).

White noise comes from a ``numpy.random.Generator`` (one stream per run), so the same
seed gives bit-identical data; the hot loops are compiled with numba and run in
steps so a long run shows progress. In the closed form two lanes that share nothing
(:func:`_gyro_lane`: ideal angle increments, attitude, the gyro's noise, processes
(innovations form, :mod:`rins_cal.processes`) and quantiser, the time stamps;
:func:`_accel_lane`: ideal velocity increments, labels, the accelerometer's) and the encoder
channel (:func:`_encoder_run`) are three chains of steps
(:func:`_gyro_run`, :func:`_accel_run`: block by block in cache, ideal part, triad, stamps,
the lost samples left out as the rows are copied), each step taken by whichever of the two
threads is free (:class:`_Chains`), each chain's steps in order. The per-sample paths pass no
array to a helper (each would cost atomic reference counting every sample, on arrays both
lanes share). The quadrature path (:mod:`rins_cal.kinematics`) is chains of steps the same way:
a step's preparation (in order), the two halves of its ideal increments (side by side), each
triad's errors, processes and quantiser, the encoder and the time stamps, each step ready once
the steps it reads are done, the lost samples left out as the rows are written. Every stream
is drawn in order by one chain, so the data do not depend on the thread count or the chunk.
"""
from __future__ import annotations

import functools
import math
import os
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np

from .jit import numba
from . import pcg
from .rotation import mat_to_quat
from .scenario import Scenario
from .config import provenance
from .scheme import Timeline
from .sensors import SensorErrors, run_rng
from .processes import (DRAW_BLOCK, ProcessState, TriadProcess, innovation_step, triad_kernel,
                        triad_kernel_gains)
from .thermal_paper import PaperThermal
from .config import InputError
from .kinematics import QuadraturePath, accel_errors_kernel, errors_kernel, gyro_errors_kernel
from .moored import MooredMotion
from .motion import BaseMotion, StaticBase
from .timing import Timing, TimingState, _stamps
from .turntable import Turntable, TurntableBase, encoder_kernel
from .buffers import POOL
from .imudata import ImuData  # noqa: F401  (defined apart: reading a dataset needs no simulator)

__all__ = ["ImuData", "simulate", "default_threads", "NOISE_STREAM", "STREAMS"]

#: stream numbers of the white noise: gyro NOISE_STREAM, accelerometer NOISE_STREAM + 1
NOISE_STREAM = 100
#: every random stream of the simulator (run_rng(seed, run, number)); new processes take new
#: numbers, so switching one on never changes another's realisation
STREAMS = {
    "gyro_white": NOISE_STREAM, "accel_white": NOISE_STREAM + 1,
    "gyro_gauss_markov": NOISE_STREAM + 2, "accel_gauss_markov": NOISE_STREAM + 3,
    "gyro_rate_random_walk": NOISE_STREAM + 4, "accel_rate_random_walk": NOISE_STREAM + 5,
    "gyro_quantiser_phase": NOISE_STREAM + 6, "accel_quantiser_phase": NOISE_STREAM + 7,
    "encoder_noise": NOISE_STREAM + 8, "time_stamp_jitter": NOISE_STREAM + 9,
    "dropped_samples": NOISE_STREAM + 10,
    "gyro_dither": NOISE_STREAM + 11, "accel_dither": NOISE_STREAM + 12,
}
#: the samples of one step of a lane of the closed-form path with the paper's thermal reading
#: (its numpy term is added between the ideal part and the triad, step by step)
LANE_STEP = 1 << 14
#: the samples of one compiled call of a lane when progress is reported (without, a lane is one
#: call for the whole run)
PROGRESS_STEP = 1 << 17
#: the samples of one step of a chain of the closed form (:class:`_Chains`): small enough that
#: the threads' last steps end close together, large enough that a step's call (some 26 us per
#: generator it unboxes) is cheap
SCHED_STEP = 1 << 16
#: the chains' costs per sample relative to one another (measured one-thread at 2 h, case (a):
#: gyro run 0.114 s, accelerometer run 0.080 s, encoder 0.045 s): the free thread takes the
#: chain with the most work left
CHAIN_COST = {"g": 1.0, "a": 0.7, "e": 0.4}
#: the quadrature path's chains (:class:`_Chains`; preparation, the ideal increments' halves,
#: gyro, accelerometer, encoder, time stamps, attitudes and labels copied past lost samples)
#: relative to one another, measured one-thread at 2 h on a wobbling base with ramped turns
#: and every new sensor error; the preparation, short and needed by the rest, first
GENERAL_COST = {"p": 100.0, "k1": 0.5, "k2": 0.5, "g": 1.0, "a": 0.8, "e": 0.3, "t": 0.1, "o": 0.1}
#: the ring of ideal-increment buffers of the quadrature path: its kinematics may run this
#: many steps ahead of the chains that read them
GENERAL_RING = 3


@numba.njit(cache=True, nogil=True)
def _bounds(seg, t0s, durs):
    """(start of the segment after ``seg``, end of ``seg``), both inf for the last segment: a
    lane's sample k lies in ``seg`` while k dt is below the first and ends in it while
    (k + 1) dt is not above the second."""
    if seg + 1 < t0s.shape[0]:
        return t0s[seg + 1], t0s[seg] + durs[seg]
    return math.inf, math.inf


@numba.njit(cache=True, nogil=True)
def _advance(seg, ta, t0s, durs):
    """The segment a time ``ta`` lies in (searched on from segment ``seg``) and its
    :func:`_bounds`. The lanes call it only when ``ta`` has reached the next segment: a call
    that takes arrays costs two reference-count operations per array (atomic, and on arrays
    both lanes read, shared between the cores), so the per-sample path takes none."""
    nseg = t0s.shape[0]
    while seg + 1 < nseg and t0s[seg + 1] <= ta:
        seg += 1
    t_next, t_end = _bounds(seg, t0s, durs)
    return seg, t_next, t_end


@numba.njit(cache=True, nogil=True, inline="always")
def _turn_terms(tau_lo, tau_hi, rate):
    """(Int cos(theta) dt, Int sin(theta) dt) over the times [tau_lo, tau_hi] since the start
    of a turn of rate ``rate``, theta = rate tau."""
    tha = rate * tau_lo
    thb = rate * tau_hi
    mid = 0.5 * (tha + thb)
    sh = math.sin(0.5 * (thb - tha))
    return 2.0 * math.cos(mid) * sh / rate, 2.0 * math.sin(mid) * sh / rate


#: within a turn the turn angle's cosine and sine advance from sample to sample by the
#: angle-addition recurrence, re-seeded from libm every TURN_RESEED samples (of the run's count)
TURN_RESEED = 16


def _exact_offsets(big_k: np.ndarray, dt: float, t0: np.ndarray) -> np.ndarray:
    """``big_k dt - t0`` exactly rounded, for whole numbers ``big_k`` (floats) nearest ``t0 / dt``
    (arrays): the product's rounding error from Dekker's exact product (Veltkamp's split), the
    difference ``fl(big_k dt) - t0`` exact by Sterbenz's lemma (the two within a factor 2), so one
    rounding of the exact sum; where the lemma's condition fails, exact rationals decide. The
    numbers of ``float(Fraction(K) * Fraction(dt) - Fraction(t0))``, some 100 times faster."""
    big_k = np.asarray(big_k, dtype=float)
    t0 = np.asarray(t0, dtype=float)
    p = big_k * dt
    split = 134217729.0                                  # 2^27 + 1
    c = split * big_k
    kh = c - (c - big_k)
    kl = big_k - kh
    c = split * dt
    dh = c - (c - dt)
    dl = dt - dh
    err = ((kh * dh - p) + kh * dl + kl * dh) + kl * dl   # exactly big_k dt - p
    e = (p - t0) + err
    ok = (p == 0.0) | ((0.5 * t0 <= p) & (p <= 2.0 * t0))
    if not ok.all():
        from fractions import Fraction

        for i in np.flatnonzero(~ok):
            e[i] = float(Fraction(float(big_k[i])) * Fraction(dt) - Fraction(float(t0[i])))
    return e


def _turn_tables(timeline: Timeline, dt: float) -> np.ndarray:
    """Per segment, for the recurrence of :func:`_turn_phase`: (2 sin(r dt / 2) / r, cos(r dt),
    sin(r dt), cos(r dt / 2), sin(r dt / 2), K, e) with K the sample nearest the segment's
    start and e = K dt - t0 exactly rounded (:func:`_exact_offsets`; the first five 0 for a
    stop), so that a time k dt - t0 in the segment is (k - K) dt + e, small numbers that lose no
    digits late in a run."""
    tt = np.zeros((len(timeline), 7))
    t0 = np.asarray(timeline.t0, dtype=float)
    tt[:, 5] = [round(t) for t in (t0 / dt).tolist()]
    tt[:, 6] = _exact_offsets(tt[:, 5], dt, t0)
    rows = {}
    for i, r in enumerate(timeline.rate.tolist()):
        if r != 0.0:
            if r not in rows:                            # a scheme turns at few rates
                d = r * dt
                rows[r] = (2.0 * math.sin(0.5 * d) / r, math.cos(d), math.sin(d), math.cos(0.5 * d),
                           math.sin(0.5 * d))
            tt[i, :5] = rows[r]
    return tt


def _turn_linear(coef, gim, tt, dt, gm, bg, sm_b, am, ba, q_seg, q_nb, axes):
    """Per turning segment, the sample-wise terms of a sample wholly inside it as linear forms in
    (cos, sin) of the turn angle at the middle of the interval, (cm, sm), and of half the angle
    at its end, (ce, se): the gyro lane's (angle increment without the thermal term: A0 + cm A1
    + sm A2; the mean gravity direction u = U0 + cm U1 + sm U2; the attitude ce Q1 + se Q2,
    Q1 = q_nb q_bs0, Q2 = q_nb (0, a) q_bs0), 26 numbers, and the accelerometer lane's velocity
    increment F0 + cm F1 + sm F2, 9 numbers."""
    def quat_mul(a, b):                                  # Hamilton, scalar first, as in the kernels
        a0, a1, a2, a3 = np.moveaxis(a, -1, 0)
        b0, b1, b2, b3 = np.moveaxis(b, -1, 0)
        return np.stack([a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
                         a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0], axis=-1)

    w = tt[:, 0][:, None]                                # 2 sin(r dt / 2) / r: Int cos dt = cm w
    lin_g = np.zeros((len(coef), 26))
    lin_g[:, 0:3] = (dt * (coef[:, 0, 0] + gim)) @ gm.T + bg * dt + (dt * coef[:, 2, 0]) @ sm_b.T
    lin_g[:, 3:6] = w * (coef[:, 0, 1] @ gm.T + coef[:, 2, 1] @ sm_b.T)
    lin_g[:, 6:9] = w * (coef[:, 0, 2] @ gm.T + coef[:, 2, 2] @ sm_b.T)
    lin_g[:, 9:12] = coef[:, 3, 0]
    lin_g[:, 12:15] = (w / dt) * coef[:, 3, 1]
    lin_g[:, 15:18] = (w / dt) * coef[:, 3, 2]
    qn = np.broadcast_to(q_nb, q_seg.shape)
    lin_g[:, 18:22] = quat_mul(qn, q_seg)
    lin_g[:, 22:26] = quat_mul(qn, quat_mul(np.concatenate([np.zeros((len(axes), 1)), axes], axis=1), q_seg))
    lin_a = np.zeros((len(coef), 9))
    lin_a[:, 0:3] = (dt * coef[:, 1, 0]) @ am.T + ba * dt
    lin_a[:, 3:6] = w * (coef[:, 1, 1] @ am.T)
    lin_a[:, 6:9] = w * (coef[:, 1, 2] @ am.T)
    return lin_g, lin_a


@numba.njit(cache=True, nogil=True, inline="always")
def _turn_phase(k, seg, rate, dt, c1, s1, c2, s2, big_k, eps, pcm, psm, pce, pse, pk, pseg):
    """(cos, sin) of the turn angle at the middle of sample k, which lies wholly inside turning
    segment ``seg``, and of half the angle at its end: seeded from libm at the segment's first
    such sample and at every TURN_RESEED-th sample of the run, else advanced from sample k - 1
    by the angle-addition recurrence, kept on the unit circle. ``c1`` .. ``eps``: the segment's
    row ``tt[seg, 1:7]`` of :func:`_turn_tables`; (``pcm``, ``psm``, ``pce``, ``pse``) the
    numbers returned for sample ``pk`` of segment ``pseg`` (the lane's carried state). The
    numbers depend only on k, never on the steps or the threads. Numbers only, no arrays (an
    array argument costs reference counting every sample)."""
    if pk == k - 1 and pseg == seg and k % TURN_RESEED != 0:
        cm = pcm * c1 - psm * s1
        sm = psm * c1 + pcm * s1
        ce = pce * c2 - pse * s2
        se = pse * c2 + pce * s2
        # back onto the unit circle (first order: the pairs drift by ulps a step)
        f = 1.5 - 0.5 * (cm * cm + sm * sm)
        cm *= f
        sm *= f
        f = 1.5 - 0.5 * (ce * ce + se * se)
        ce *= f
        se *= f
    else:
        kr = k - big_k
        mid = rate * ((kr + 0.5) * dt + eps)
        half = 0.5 * rate * ((kr + 1.0) * dt + eps)
        cm = math.cos(mid)
        sm = math.sin(mid)
        ce = math.cos(half)
        se = math.sin(half)
    return cm, sm, ce, se


@numba.njit(cache=True, nogil=True)
def _span_integrals(seg, k, dt, t0s, durs, rates, coef, gim, tt, integ):
    """The integrals over sample k's interval [k dt, (k+1) dt] when it crosses segment
    boundaries, piece by piece from segment ``seg`` on (libm in the turning pieces):
    ``integ[v]`` = Int mat_sb(t) vec_b[v] dt for the four base vectors of
    :func:`_segment_coefficients`. The times since each segment's start are those of
    :func:`_turn_tables` (``tt``): (k - K) dt + e at the interval's ends, the segment's
    duration at its end. Returns the segment at the interval's end and the gimbal's angle
    increment (3 numbers, in s)."""
    nseg = t0s.shape[0]
    for v in range(4):
        for c in range(3):
            integ[v, c] = 0.0
    gim0 = 0.0
    gim1 = 0.0
    gim2 = 0.0
    ta = k * dt
    tb = (k + 1) * dt
    t = ta
    while True:
        while seg + 1 < nseg and t0s[seg + 1] <= t:
            seg += 1
        s_end = t0s[seg] + durs[seg] if seg + 1 < nseg else 1e300
        tau_lo = (k - tt[seg, 5]) * dt + tt[seg, 6] if t == ta else t - t0s[seg]
        if tb <= s_end:
            t_hi = tb
            tau_hi = (k + 1 - tt[seg, 5]) * dt + tt[seg, 6]
        else:
            t_hi = s_end
            tau_hi = durs[seg]
        h = tau_hi - tau_lo
        r_ = rates[seg]
        if r_ == 0.0:
            for v in range(4):
                for c in range(3):
                    integ[v, c] += h * coef[seg, v, 0, c]
        else:
            ic, is_ = _turn_terms(tau_lo, tau_hi, r_)
            for v in range(4):
                for c in range(3):
                    integ[v, c] += h * coef[seg, v, 0, c] + ic * coef[seg, v, 1, c] + is_ * coef[seg, v, 2, c]
            gim0 += h * gim[seg, 0]
            gim1 += h * gim[seg, 1]
            gim2 += h * gim[seg, 2]
        if t_hi >= tb or seg + 1 >= nseg:
            break
        t = t_hi
    return seg, gim0, gim1, gim2


@numba.njit(cache=True, nogil=True)
def _gyro_lane(k0, m, dt, t0s, durs, rates, coef, gim, q_seg, q_nb, axes, gm, bg, sm_b, gth, tau_state,
               decay, tau_c, rng, sg, tt, lin, phase, iphase, dth_out, q_out, seg_state, pre, pcov, pcoef,
               gains):
    """The gyro lane's ideal part, samples k0 .. k0+m-1: angle increments (closed form of the
    segment coefficients ``coef``, see :func:`_segment_coefficients`, rows 0 (Earth rate),
    2 (field), 3 (gravity direction) and the gimbal rate ``gim``) with the deterministic errors
    and the thermal lag (state ``tau_state`` carried), plus the white noise ``sg`` times
    ``rng``'s draws (none drawn for 0; a triad with processes or a quantiser has its noise from
    :func:`rins_cal.processes.triad_kernel`); and the true attitude at the end of each interval.
    The thermal lag is exact for constant u over an interval: Int tau dt = u dt + (tau0 - u) T (1 - e).

    A sample wholly inside a stop takes a fast path: everything but the thermal lag and the
    noise is constant through the stop, so the constant part of each sum is formed once per
    stop (the numbers of the former kernel to the bit). A sample wholly inside a turn takes the
    recurrence of :func:`_turn_phase` (tables ``tt`` of :func:`_turn_tables`, state ``phase``,
    ``iphase`` carried) and the segment's linear forms ``lin`` (:func:`_turn_linear`); a
    sample across a segment boundary is integrated piece by piece (:func:`_span_integrals`)."""
    seg = seg_state[0]
    t_next, t_end = _bounds(seg, t0s, durs)
    # ``pre``: the triad's innovations recursion (rins_cal.processes.innovation_step) advanced
    # here, its gains and sqrt(S) into ``gains`` for triad_kernel_gains: its latency-bound chain
    # runs beside this lane's arithmetic
    c00, c01, c11 = pcov[0], pcov[1], pcov[2]
    cph, ch0, ch1, cq0, cq1, ca0, ca1, caq, crr = (pcoef[2], pcoef[3], pcoef[4], pcoef[5], pcoef[6], pcoef[7],
                                                   pcoef[8], pcoef[9], pcoef[10])
    pcm, psm, pce, pse, pk, pseg = phase[0], phase[1], phase[2], phase[3], iphase[0], iphase[1]
    integ = np.zeros((4, 3))
    tmp = np.zeros(3)
    pre_th = np.zeros(3)
    u_stop = np.zeros(3)
    i3 = np.zeros(3)
    q_stop = np.zeros(4)
    xv = np.zeros(3)
    qv = np.zeros(4)
    cached = -1
    g0, g1, g2 = tau_state[0], tau_state[1], tau_state[2]
    ch = shh = 0.0
    zb = np.zeros(3 * DRAW_BLOCK)
    for j in range(m):
        k = k0 + j
        # the white noise drawn a block at a time in stream order (3 a sample): no generator
        # call on the per-sample path (it would spill the carried numbers)
        iz = 3 * (j % DRAW_BLOCK)
        if sg > 0.0 and iz == 0:
            pcg.fill(rng, True, zb, 3 * min(DRAW_BLOCK, m - j))
        seg_before = seg
        ta = k * dt
        tb = (k + 1) * dt
        if ta >= t_next:
            seg, t_next, t_end = _advance(seg, ta, t0s, durs)
        whole = tb <= t_end
        stop = rates[seg] == 0.0 and whole
        inside = rates[seg] != 0.0 and whole
        if stop:
            if cached != seg:
                cached = seg
                for c in range(3):
                    i3[c] = dt * coef[seg, 3, 0, c]
                    u_stop[c] = i3[c] / dt
                w0 = dt * coef[seg, 0, 0, 0] + 0.0
                w1 = dt * coef[seg, 0, 0, 1] + 0.0
                w2 = dt * coef[seg, 0, 0, 2] + 0.0
                b0 = dt * coef[seg, 2, 0, 0]
                b1 = dt * coef[seg, 2, 0, 1]
                b2 = dt * coef[seg, 2, 0, 2]
                for c in range(3):
                    pre_th[c] = (gm[c, 0] * w0 + gm[c, 1] * w1 + gm[c, 2] * w2 + bg[c] * dt
                                 + sm_b[c, 0] * b0 + sm_b[c, 1] * b1 + sm_b[c, 2] * b2)
                p0 = q_seg[seg, 0]
                p1 = q_seg[seg, 1]
                p2 = q_seg[seg, 2]
                p3 = q_seg[seg, 3]
                q_stop[0] = q_nb[0] * p0 - q_nb[1] * p1 - q_nb[2] * p2 - q_nb[3] * p3
                q_stop[1] = q_nb[0] * p1 + q_nb[1] * p0 + q_nb[2] * p3 - q_nb[3] * p2
                q_stop[2] = q_nb[0] * p2 - q_nb[1] * p3 + q_nb[2] * p0 + q_nb[3] * p1
                q_stop[3] = q_nb[0] * p3 + q_nb[1] * p2 - q_nb[2] * p1 + q_nb[3] * p0
            if tau_c > 0.0:
                u = u_stop[0]
                tmp[0] = u * dt + (g0 - u) * (1.0 - decay) * tau_c
                g0 = u + (g0 - u) * decay
                u = u_stop[1]
                tmp[1] = u * dt + (g1 - u) * (1.0 - decay) * tau_c
                g1 = u + (g1 - u) * decay
                u = u_stop[2]
                tmp[2] = u * dt + (g2 - u) * (1.0 - decay) * tau_c
                g2 = u + (g2 - u) * decay
            else:
                for c in range(3):
                    tmp[c] = i3[c]
            for c in range(3):
                ng = zb[iz + c] * sg if sg > 0.0 else 0.0
                xv[c] = pre_th[c] + gth[c, 0] * tmp[0] + gth[c, 1] * tmp[1] + gth[c, 2] * tmp[2] + ng
            for c in range(4):
                qv[c] = q_stop[c]
        elif inside:
            # wholly inside a turn: every term is linear in (cos, sin) of the turn angle at the
            # middle of the interval (Int cos dt = cos(mid) 2 sin(r dt / 2) / r), the attitude in
            # those of the half angle at its end; the segment's vectors lin[seg] (_turn_linear)
            cm, sm, ce, se = _turn_phase(k, seg, rates[seg], dt, tt[seg, 1], tt[seg, 2], tt[seg, 3], tt[seg, 4],
                                         tt[seg, 5], tt[seg, 6], pcm, psm, pce, pse, pk, pseg)
            pcm, psm, pce, pse, pk, pseg = cm, sm, ce, se, k, seg
            if tau_c > 0.0:
                u = lin[seg, 9] + cm * lin[seg, 12] + sm * lin[seg, 15]
                tmp[0] = u * dt + (g0 - u) * (1.0 - decay) * tau_c
                g0 = u + (g0 - u) * decay
                u = lin[seg, 10] + cm * lin[seg, 13] + sm * lin[seg, 16]
                tmp[1] = u * dt + (g1 - u) * (1.0 - decay) * tau_c
                g1 = u + (g1 - u) * decay
                u = lin[seg, 11] + cm * lin[seg, 14] + sm * lin[seg, 17]
                tmp[2] = u * dt + (g2 - u) * (1.0 - decay) * tau_c
                g2 = u + (g2 - u) * decay
            else:
                for c in range(3):
                    tmp[c] = (lin[seg, 9 + c] + cm * lin[seg, 12 + c] + sm * lin[seg, 15 + c]) * dt
            for c in range(3):
                xv[c] = (lin[seg, c] + cm * lin[seg, 3 + c] + sm * lin[seg, 6 + c]
                         + gth[c, 0] * tmp[0] + gth[c, 1] * tmp[1] + gth[c, 2] * tmp[2]
                         + (zb[iz + c] * sg if sg > 0.0 else 0.0))
            for c in range(4):
                qv[c] = ce * lin[seg, 18 + c] + se * lin[seg, 22 + c]
        else:
            seg, gim0, gim1, gim2 = _span_integrals(seg_before, k, dt, t0s, durs, rates, coef, gim, tt, integ)
            t_next, t_end = _bounds(seg, t0s, durs)
            if rates[seg] != 0.0:
                half = 0.5 * rates[seg] * ((k + 1 - tt[seg, 5]) * dt + tt[seg, 6])
                ch = math.cos(half)
                shh = math.sin(half)
        if not stop and not inside:
            w0 = integ[0, 0] + gim0
            w1 = integ[0, 1] + gim1
            w2 = integ[0, 2] + gim2
            # thermal lag tau' = (u - tau)/T, u the mean gravity direction over the interval
            if tau_c > 0.0:
                u = integ[3, 0] / dt
                tmp[0] = u * dt + (g0 - u) * (1.0 - decay) * tau_c
                g0 = u + (g0 - u) * decay
                u = integ[3, 1] / dt
                tmp[1] = u * dt + (g1 - u) * (1.0 - decay) * tau_c
                g1 = u + (g1 - u) * decay
                u = integ[3, 2] / dt
                tmp[2] = u * dt + (g2 - u) * (1.0 - decay) * tau_c
                g2 = u + (g2 - u) * decay
            else:
                for c in range(3):
                    tmp[c] = integ[3, c]
            for c in range(3):
                xv[c] = (gm[c, 0] * w0 + gm[c, 1] * w1 + gm[c, 2] * w2 + bg[c] * dt
                         + sm_b[c, 0] * integ[2, 0] + sm_b[c, 1] * integ[2, 1] + sm_b[c, 2] * integ[2, 2]
                         + gth[c, 0] * tmp[0] + gth[c, 1] * tmp[1] + gth[c, 2] * tmp[2]
                         + (zb[iz + c] * sg if sg > 0.0 else 0.0))
            # attitude at the end of the interval: q_ns = q_nb * q(a, theta) * q_bs0
            qb0 = q_seg[seg, 0]
            qb1 = q_seg[seg, 1]
            qb2 = q_seg[seg, 2]
            qb3 = q_seg[seg, 3]
            if rates[seg] != 0.0:
                qa1 = axes[seg, 0] * shh
                qa2 = axes[seg, 1] * shh
                qa3 = axes[seg, 2] * shh
                p0 = ch * qb0 - qa1 * qb1 - qa2 * qb2 - qa3 * qb3
                p1 = ch * qb1 + qa1 * qb0 + qa2 * qb3 - qa3 * qb2
                p2 = ch * qb2 - qa1 * qb3 + qa2 * qb0 + qa3 * qb1
                p3 = ch * qb3 + qa1 * qb2 - qa2 * qb1 + qa3 * qb0
            else:
                p0 = qb0
                p1 = qb1
                p2 = qb2
                p3 = qb3
            qv[0] = q_nb[0] * p0 - q_nb[1] * p1 - q_nb[2] * p2 - q_nb[3] * p3
            qv[1] = q_nb[0] * p1 + q_nb[1] * p0 + q_nb[2] * p3 - q_nb[3] * p2
            qv[2] = q_nb[0] * p2 - q_nb[1] * p3 + q_nb[2] * p0 + q_nb[3] * p1
            qv[3] = q_nb[0] * p3 + q_nb[1] * p2 - q_nb[2] * p1 + q_nb[3] * p0
        for c in range(3):
            dth_out[j, c] = xv[c]
        for c in range(4):
            q_out[j, c] = qv[c]
        if pre:
            c00, c01, c11, gk0, gk1, gss = innovation_step(c00, c01, c11, cph, ch0, ch1, cq0, cq1, ca0, ca1, caq, crr)
            gains[j, 0] = gk0
            gains[j, 1] = gk1
            gains[j, 2] = gss
    seg_state[0] = seg
    phase[0], phase[1], phase[2], phase[3], iphase[0], iphase[1] = pcm, psm, pce, pse, pk, pseg
    if pre:
        pcov[0], pcov[1], pcov[2] = c00, c01, c11
    tau_state[0], tau_state[1], tau_state[2] = g0, g1, g2


@numba.njit(cache=True, nogil=True)
def _accel_lane(k0, m, dt, t0s, durs, rates, coef, gim, am, ba, rng, sa, tt, lin, phase, iphase, seg_labels,
                seg_turn, dv_out, lab_out, turn_out, seg_state, pre, pcov, pcoef, gains):
    """The accelerometer lane's ideal part, beside :func:`_gyro_lane`: velocity increments
    (row 1 of ``coef``, the specific force) with the deterministic errors, plus the white noise
    ``sa``; and each interval's stop label and turn number."""
    seg = seg_state[0]
    t_next, t_end = _bounds(seg, t0s, durs)
    # ``pre``: the triad's innovations recursion (rins_cal.processes.innovation_step) advanced
    # here, its gains and sqrt(S) into ``gains`` for triad_kernel_gains: its latency-bound chain
    # runs beside this lane's arithmetic
    c00, c01, c11 = pcov[0], pcov[1], pcov[2]
    cph, ch0, ch1, cq0, cq1, ca0, ca1, caq, crr = (pcoef[2], pcoef[3], pcoef[4], pcoef[5], pcoef[6], pcoef[7],
                                                   pcoef[8], pcoef[9], pcoef[10])
    pcm, psm, pce, pse, pk, pseg = phase[0], phase[1], phase[2], phase[3], iphase[0], iphase[1]
    pre_dv = np.zeros(3)
    xv = np.zeros(3)
    integ = np.zeros((4, 3))
    cached = -1
    zb = np.zeros(3 * DRAW_BLOCK)
    for j in range(m):
        k = k0 + j
        iz = 3 * (j % DRAW_BLOCK)
        if sa > 0.0 and iz == 0:
            pcg.fill(rng, True, zb, 3 * min(DRAW_BLOCK, m - j))
        seg_before = seg
        ta = k * dt
        tb = (k + 1) * dt
        if ta >= t_next:
            seg, t_next, t_end = _advance(seg, ta, t0s, durs)
        whole = tb <= t_end
        seg_start = seg          # the segment the interval starts in
        if rates[seg] == 0.0 and whole:
            if cached != seg:
                cached = seg
                f0 = dt * coef[seg, 1, 0, 0]
                f1 = dt * coef[seg, 1, 0, 1]
                f2 = dt * coef[seg, 1, 0, 2]
                for c in range(3):
                    pre_dv[c] = am[c, 0] * f0 + am[c, 1] * f1 + am[c, 2] * f2 + ba[c] * dt
            for c in range(3):
                na = zb[iz + c] * sa if sa > 0.0 else 0.0
                xv[c] = pre_dv[c] + na
            lab = seg_labels[seg]
            trn = seg_turn[seg]
        elif rates[seg] != 0.0 and whole:
            # wholly inside a turn: the gyro lane's recurrence, the same numbers; the segment's
            # vectors lin[seg] (_turn_linear)
            cm, sm, ce, se = _turn_phase(k, seg, rates[seg], dt, tt[seg, 1], tt[seg, 2], tt[seg, 3], tt[seg, 4],
                                         tt[seg, 5], tt[seg, 6], pcm, psm, pce, pse, pk, pseg)
            pcm, psm, pce, pse, pk, pseg = cm, sm, ce, se, k, seg
            for c in range(3):
                xv[c] = (lin[seg, c] + cm * lin[seg, 3 + c] + sm * lin[seg, 6 + c]
                         + (zb[iz + c] * sa if sa > 0.0 else 0.0))
            lab = seg_labels[seg]
            trn = seg_turn[seg]
        else:
            seg, _, _, _ = _span_integrals(seg_before, k, dt, t0s, durs, rates, coef, gim, tt, integ)
            t_next, t_end = _bounds(seg, t0s, durs)
            i0 = integ[1, 0]
            i1 = integ[1, 1]
            i2 = integ[1, 2]
            for c in range(3):
                xv[c] = (am[c, 0] * i0 + am[c, 1] * i1 + am[c, 2] * i2
                         + ba[c] * dt + (zb[iz + c] * sa if sa > 0.0 else 0.0))
            # an interval that spans a segment boundary belongs to no stop
            lab = seg_labels[seg] if seg == seg_start else -1
            trn = seg_turn[seg]
        for c in range(3):
            dv_out[j, c] = xv[c]
        lab_out[j] = lab
        turn_out[j] = trn
        if pre:
            c00, c01, c11, gk0, gk1, gss = innovation_step(c00, c01, c11, cph, ch0, ch1, cq0, cq1, ca0, ca1, caq, crr)
            gains[j, 0] = gk0
            gains[j, 1] = gk1
            gains[j, 2] = gss
    seg_state[0] = seg
    phase[0], phase[1], phase[2], phase[3], iphase[0], iphase[1] = pcm, psm, pce, pse, pk, pseg
    if pre:
        pcov[0], pcov[1], pcov[2] = c00, c01, c11


#: samples of a lane's block in :func:`_gyro_run` / :func:`_accel_run`: their ideal increments,
#: then their processes, quantiser and time stamps or encoder, then the kept rows copied out,
#: while the block is in the core's cache
LANE_BLOCK = 2048


@numba.njit(cache=True, nogil=True)
def _kept_rows(src, dst, o, kb, drops, di):
    """Copy the rows of a block (``src``: samples kb, kb+1, ...) that are not lost (``drops``,
    sorted, from index ``di`` on) into ``dst`` from row ``o``; returns (next row, next drop
    index)."""
    nd = drops.shape[0]
    for jj in range(src.shape[0]):
        if di < nd and drops[di] == kb + jj:
            di += 1
            continue
        dst[o] = src[jj]
        o += 1
    return o, di


@numba.njit(cache=True, nogil=True)
def _gyro_run(k0, m, o0, drops, dt, t0s, durs, rates, coef, gim, q_seg, q_nb, axes, gm, bg, sm_b, gth, tau_state,
              decay, tau_c, rng, sg, tt, lin, phase, iphase, seg_state, fin, targs, stamp, jitter, rng_j,
              dth_out, q_out, t_out):
    """The gyro lane of samples k0 .. k0+m-1 in one call, :data:`LANE_BLOCK` samples at a time:
    :func:`_gyro_lane`'s ideal increments and attitudes, then (``fin``) the triad's noise,
    processes and quantiser (:func:`rins_cal.processes.triad_kernel`, its arguments ``targs``
    after the increments) and (``stamp``) the time stamps (:func:`rins_cal.timing._stamps`),
    in place in the outputs from row ``o0`` on, or, for a block with lost samples (``drops``,
    sorted sample numbers), through buffers whose kept rows are copied out. Returns the next
    free row. One call for a whole run
    costs one unboxing of each generator (some 26 us apiece), not one per step."""
    bd = np.empty((LANE_BLOCK, 3))
    bq = np.empty((LANE_BLOCK, 4))
    bt = np.empty(LANE_BLOCK)
    bg_ = np.empty((LANE_BLOCK, 3))
    pre = fin and targs[1][1] > 0.0                # active processes: their recursion in the lane
    nd = drops.shape[0]
    di = np.searchsorted(drops, k0)
    o = o0
    for b0 in range(0, m, LANE_BLOCK):
        mb = min(LANE_BLOCK, m - b0)
        kb = k0 + b0
        lost = di < nd and drops[di] < kb + mb
        if lost:                       # through the buffers, the kept rows copied out below
            sd, sq, st = bd[:mb], bq[:mb], bt[:mb]
        else:                          # in place: the block's rows are its samples
            sd, sq = dth_out[o:o + mb], q_out[o:o + mb]
            st = t_out[o:o + mb] if stamp else bt[:mb]
        _gyro_lane(kb, mb, dt, t0s, durs, rates, coef, gim, q_seg, q_nb, axes, gm, bg, sm_b, gth, tau_state,
                   decay, tau_c, rng, sg, tt, lin, phase, iphase, sd, sq, seg_state, pre, targs[2], targs[1],
                   bg_[:mb])
        if pre:
            triad_kernel_gains(sd, bg_[:mb], *targs)
        elif fin:
            triad_kernel(sd, *targs)
        if stamp:
            _stamps(kb, dt, jitter, rng_j, st)
        if not lost:
            o += mb
            continue
        _kept_rows(bq[:mb], q_out, o, kb, drops, di)
        if stamp:
            _kept_rows(bt[:mb], t_out, o, kb, drops, di)
        o, di = _kept_rows(bd[:mb], dth_out, o, kb, drops, di)
    return o


@numba.njit(cache=True, nogil=True)
def _accel_run(k0, m, o0, drops, dt, t0s, durs, rates, coef, gim, am, ba, rng, sa, tt, lin, phase, iphase,
               seg_labels, seg_turn, seg_state, fin, targs, dv_out, lab_out, turn_out):
    """The accelerometer lane's counterpart of :func:`_gyro_run`: :func:`_accel_lane`, then
    (``fin``) the triad (``targs``), block by block, the kept rows copied out from row ``o0``.
    Returns the next free row."""
    bv = np.empty((LANE_BLOCK, 3))
    bl = np.empty(LANE_BLOCK, dtype=np.int8)
    bn = np.empty(LANE_BLOCK, dtype=np.int16)
    bg_ = np.empty((LANE_BLOCK, 3))
    pre = fin and targs[1][1] > 0.0
    nd = drops.shape[0]
    di = np.searchsorted(drops, k0)
    o = o0
    for b0 in range(0, m, LANE_BLOCK):
        mb = min(LANE_BLOCK, m - b0)
        kb = k0 + b0
        lost = di < nd and drops[di] < kb + mb
        if lost:
            sv, sl, sn = bv[:mb], bl[:mb], bn[:mb]
        else:
            sv, sl, sn = dv_out[o:o + mb], lab_out[o:o + mb], turn_out[o:o + mb]
        _accel_lane(kb, mb, dt, t0s, durs, rates, coef, gim, am, ba, rng, sa, tt, lin, phase, iphase, seg_labels,
                    seg_turn, sv, sl, sn, seg_state, pre, targs[2], targs[1], bg_[:mb])
        if pre:
            triad_kernel_gains(sv, bg_[:mb], *targs)
        elif fin:
            triad_kernel(sv, *targs)
        if not lost:
            o += mb
            continue
        _kept_rows(bl[:mb], lab_out, o, kb, drops, di)
        _kept_rows(bn[:mb], turn_out, o, kb, drops, di)
        o, di = _kept_rows(bv[:mb], dv_out, o, kb, drops, di)
    return o


@numba.njit(cache=True, nogil=True)
def _encoder_run(k0, m, o0, drops, eargs, enc_state, enc_out):
    """The encoder channel of samples k0 .. k0+m-1 (:func:`rins_cal.turntable.encoder_kernel`,
    its arguments ``eargs`` before the output, state ``enc_state`` carried) block by block, the
    kept rows copied out from row ``o0``. Returns the next free row. A chain of its own
    (:class:`_Chains`), so that either thread can take its steps."""
    be = np.empty((LANE_BLOCK, 2))
    nd = drops.shape[0]
    di = np.searchsorted(drops, k0)
    o = o0
    for b0 in range(0, m, LANE_BLOCK):
        mb = min(LANE_BLOCK, m - b0)
        kb = k0 + b0
        if not (di < nd and drops[di] < kb + mb):
            encoder_kernel(kb, *eargs, enc_out[o:o + mb], enc_state)
            o += mb
            continue
        encoder_kernel(kb, *eargs, be[:mb], enc_state)
        o, di = _kept_rows(be[:mb], enc_out, o, kb, drops, di)
    return o


def _close_gaps(arrays, o0: int, k0: int, m: int, drops: np.ndarray) -> None:
    """Drop the lost samples' rows of one step: samples k0 .. k0+m-1 sit in rows o0 .. o0+m-1
    of each array; the kept ones move down over the lost ones (``drops``, sorted sample
    numbers), run by run, so rows o0 .. o0+m-1-(losses in the step) end up the kept samples."""
    lo, hi = np.searchsorted(drops, [k0, k0 + m])
    if lo == hi:
        return
    dst = o0 + int(drops[lo]) - k0
    src = dst + 1
    for i in range(lo + 1, hi + 1):
        end = o0 + (int(drops[i]) - k0 if i < hi else m)
        run = end - src
        if run > 0:
            for a in arrays:
                a[dst:dst + run] = a[src:src + run]
        dst += run
        src = end + 1


def _segment_coefficients(timeline: Timeline, vecs_b: np.ndarray):
    """Per-segment (constant, cos, sin) parts of mat_sb(t) @ v for each base vector v
    (``(3,)``, or ``(n_seg, 3)`` for one value per segment), and the gimbal rate in s.
    In a turn about a with angle theta,
    R(a, -theta) v = a (a.v) + (v - a (a.v)) cos(theta) - (a x v) sin(theta)."""
    m0t = np.transpose(timeline.mat_bs0, (0, 2, 1))              # mat_s0b per segment
    a = timeline.axis_b
    turning = timeline.rate != 0
    coef = np.zeros((len(timeline), len(vecs_b), 3, 3))
    for v, vec in enumerate(vecs_b):
        vec = np.broadcast_to(np.asarray(vec, dtype=float), a.shape)
        d = np.einsum("si,si->s", a, vec)
        const = np.where(turning[:, None], a * d[:, None], vec)
        cos_p = np.where(turning[:, None], vec - a * d[:, None], 0.0)
        sin_p = np.where(turning[:, None], -np.cross(a, vec), 0.0)
        coef[:, v, 0] = np.einsum("sij,sj->si", m0t, const)
        coef[:, v, 1] = np.einsum("sij,sj->si", m0t, cos_p)
        coef[:, v, 2] = np.einsum("sij,sj->si", m0t, sin_p)
    gim = np.einsum("sij,sj->si", m0t, a * timeline.rate[:, None])
    return coef, gim


@dataclass
class _Triad:
    """One sensor triad's stochastic part (:mod:`rins_cal.processes`)."""

    proc: TriadProcess
    state: ProcessState
    coef: np.ndarray
    rng: np.ndarray | np.random.Generator        # a stream as the kernels take it (rins_cal.pcg.stream)
    dithered: bool
    rng_dither: np.ndarray | np.random.Generator
    gm0: np.ndarray
    remainder0: np.ndarray

    @property
    def finishes(self) -> bool:
        """Whether rins_cal.processes finishes this triad (processes or a quantiser)."""
        return self.proc.active or self.proc.quantum > 0

    @property
    def kernel_args(self) -> tuple:
        """The arguments of :func:`rins_cal.processes.triad_kernel` after the increments."""
        st = self.state
        return (self.rng, self.coef, st.cov, st.xhat, self.proc.quantum, self.dithered, st.remainder, st.dither,
                self.rng_dither)

    @property
    def lane_args(self) -> tuple:
        """The same for the lanes (:func:`_gyro_lane`, :func:`_accel_lane`), after the white noise."""
        return self.kernel_args[1:]


def _after(fut, fn, *args):
    """``fn(*args)`` once ``fut`` (a future, or None) is done."""
    if fut is not None:
        fut.result()
    return fn(*args)


def _finish(gyro: _Triad, accel: _Triad, dth, dv):
    """The noise, processes and quantisers of the triads that have them."""
    for tr, x in ((gyro, dth), (accel, dv)):
        if tr.finishes:
            triad_kernel(x, *tr.kernel_args)


@functools.lru_cache(maxsize=8)
def _cached_timeline(scheme, duration, turntable) -> Timeline:
    return scheme.timeline(duration, turntable=turntable)


def _scheme_timeline(scheme, duration: float, turntable) -> Timeline:
    """The scheme's timeline over ``duration``, built once per (scheme, duration, turntable)
    and kept (the 8 last): a Monte Carlo simulates the same scheme run after run, and for a
    2 h run of the 16-position scheme building it costs about a tenth of the simulation.
    The simulator only reads it."""
    try:
        return _cached_timeline(scheme, float(duration), turntable)
    except TypeError:                   # an unhashable scheme or turntable: build it each time
        return scheme.timeline(duration, turntable=turntable)


class _Chains:
    """Chains of steps shared by the threads: ``chains`` maps a name to ``fn(k0, m)``, which must
    see its chain's steps in order (its streams and carried state), one at a time. Each thread
    calls :meth:`work`: it takes the next step of the ready chain with the most work left
    (``cost`` per sample), runs it, and so on until every step is handed out; with nothing
    ready it waits for a step to end. The steps are ``bounds`` (``(k0, m)``, every chain the
    same; default: ``step`` samples each). ``after`` maps a chain to the steps it waits for,
    ``(other, lag)``: its step s is ready once ``other``'s step s + lag is done (lag 0: the
    same step; lag -R: a ring of R buffers, step s - R done with its slot). The data cannot
    depend on which thread runs what; a thread without a core simply runs fewer steps."""

    def __init__(self, chains: dict, n: int, step: int, cost: dict, bounds=None, after=None):
        self.chains, self.n, self.cost = chains, n, cost
        self.bounds = bounds if bounds is not None else [(k0, min(step, n - k0)) for k0 in range(0, n, step)]
        self.after = after or {}
        self.left = [n - k0 for k0, _ in self.bounds]
        self.next = dict.fromkeys(chains, 0)          # the next step to hand out
        self.done = dict.fromkeys(chains, 0)          # steps done (in order: one at a time)
        self.busy: set = set()
        self.error: BaseException | None = None
        self.cond = threading.Condition()

    def _ready(self, c) -> bool:
        s = self.next[c]
        return (c not in self.busy and s < len(self.bounds)
                and all(self.done[o] >= s + 1 + lag for o, lag in self.after.get(c, ())))

    def work(self, progress=None):
        """Run steps until none is left to hand out; ``progress(done, n)`` after each of this
        thread's steps (done: the samples every chain has finished)."""
        nb = len(self.bounds)
        while True:
            with self.cond:
                while True:
                    if self.error is not None:
                        return
                    free = [c for c in self.chains if self._ready(c)]
                    if free:
                        break
                    if all(s >= nb for s in self.next.values()):
                        return
                    self.cond.wait()
                c = max(free, key=lambda c: self.left[self.next[c]] * self.cost.get(c, 1.0))
                s = self.next[c]
                self.next[c] = s + 1
                self.busy.add(c)
            k0, m = self.bounds[s]
            try:
                self.chains[c](k0, m)
            except BaseException as exc:
                with self.cond:
                    self.error = exc
                    self.cond.notify_all()
                raise
            with self.cond:
                self.busy.discard(c)
                self.done[c] = s + 1
                self.cond.notify_all()
                d = min(self.done.values())
            done = self.bounds[d - 1][0] + self.bounds[d - 1][1] if d > 0 else 0
            if progress is not None and 0 < done < self.n:
                progress(done, self.n)


_SIDE = threading.local()


def _side_pool() -> ThreadPoolExecutor:
    """The calling thread's own worker for the second thread of :func:`simulate`, made once and
    kept (a thread's start is some 0.2 ms a call, a Monte Carlo's many calls); made anew in a
    forked child, which inherits the object but not its thread."""
    pool = getattr(_SIDE, "pool", None)
    if pool is None or _SIDE.pid != os.getpid():
        pool = _SIDE.pool = ThreadPoolExecutor(max_workers=1, thread_name_prefix="rins-cal-simulate")
        _SIDE.pid = os.getpid()
    return pool


def _run_chains(sched: _Chains, n_threads: int, progress, make_meta):
    """Run ``sched``'s steps on this thread and (``n_threads`` > 1) on the calling thread's
    worker (:func:`_side_pool`); returns ``make_meta()``, made here while the worker starts."""
    side = _side_pool().submit(sched.work) if n_threads > 1 else None
    try:
        meta = make_meta()
        sched.work(progress)
    finally:
        if side is not None:
            side.result()
    return meta


def default_threads() -> int:
    """Threads the simulator uses by default: 2 where the machine has them (the main kernel
    and the side streams), else 1. The data do not depend on it."""
    return 2 if (os.cpu_count() or 1) >= 2 else 1


def _pieces(k0: int, m: int, drops: np.ndarray):
    """``(a, b, o)``: samples k0 .. k0+m-1 in pieces a .. b-1 whose samples go to rows o ..
    o+b-a-1 (o = a minus the lost samples before a), each piece ending with a lost sample
    (or the step): its row is the next kept sample's, which the piece after overwrites, so a
    chain that writes its pieces in order leaves the lost samples out without moving a row."""
    lo, hi = np.searchsorted(drops, [k0, k0 + m])
    a, o = k0, k0 - int(lo)
    for i in range(int(lo), int(hi)):
        b = int(drops[i]) + 1
        yield a, b, o
        o += b - a - 1
        a = b
    if a < k0 + m:
        yield a, k0 + m, o


def _phase_tables(timeline: Timeline):
    """Flat arrays of the timeline's turn profiles for the kernels."""
    profs = timeline.profiles or []
    n_seg = len(timeline)
    idx = (np.asarray(timeline.profile_index, dtype=np.int64) if timeline.profile_index is not None
           else np.full(n_seg, -1, dtype=np.int64))
    if not profs:
        return idx, np.zeros(1, np.int64), np.ones(1, np.int64), np.zeros(1), np.zeros((1, 4)), np.ones(1), np.zeros(1)
    ph_n = np.array([len(p.t) for p in profs], dtype=np.int64)
    ph_start = np.concatenate([[0], np.cumsum(ph_n)[:-1]]).astype(np.int64)
    return (idx, ph_start, ph_n, np.concatenate([p.t for p in profs]), np.concatenate([p.coef for p in profs]),
            np.array([p.duration for p in profs]), np.array([p.angle for p in profs]))


def simulate(scenario: Scenario, errors: SensorErrors | None = None, *, run: int = 0,
             duration: float | None = None, timeline: Timeline | None = None,
             field_n: np.ndarray | None = None, chunk: int = 1 << 20, progress=None,
             base: BaseMotion | None = None, turntable: Turntable | None = None,
             timing: Timing | None = None, threads: int | None = None) -> ImuData:
    """Simulate the IMU of ``scenario`` with the error realisation ``errors``.

    ``errors`` defaults to a draw of the scenario's error table for ``run``; every random
    stream is one of :data:`STREAMS` of the same run, so the data do not depend on
    ``chunk``. ``timeline`` overrides the scheme's (calibration procedures pass their own).
    ``progress(done, total)`` is called after each chunk.

    The realistic instrument (SPEC "Realistic instrument, turntable and base"), each default
    taken from ``scenario.instrument`` when the scenario file has the section:
    ``turntable`` (:class:`rins_cal.turntable.Turntable`: ramped turns, encoders, axis
    non-orthogonality; used to build the timeline when none is given), ``base`` (any
    :class:`rins_cal.motion.BaseMotion`: a wobbling turntable base, a rolling ship; it
    replaces ``scenario.mat_nb``) and ``timing`` (:class:`rins_cal.timing.Timing`: time
    stamps with jitter, dropped samples). A static base with constant-rate turns takes the
    closed-form path; anything else the quadrature path of :mod:`rins_cal.kinematics`.

    ``threads`` (default :func:`default_threads`): the random streams of the processes, the
    encoder and the time stamps are drawn on a second thread beside the main kernel; every
    stream is drawn in order by one thread, so the data are bit-identical for any value.
    """
    if errors is None:
        errors = scenario.errors.draw(scenario.seed, run)
    inst = getattr(scenario, "instrument", None)
    if inst is not None:
        turntable = inst.turntable if turntable is None else turntable
        base = inst.make_base(scenario) if base is None else base
        timing = inst.timing if timing is None else timing
    duration = scenario.duration if duration is None else float(duration)
    if timeline is None:
        if turntable is None:
            turntable = getattr(scenario.scheme, "turntable", None)
        try:
            timeline = _scheme_timeline(scenario.scheme, duration, turntable)
        except ValueError as exc:          # a turn no gimbal makes, with encoders or non-orthogonality
            raise InputError(str(exc), source=scenario.scheme.source or None, key="turntable",
                             fix="encoders and non-orthogonality need turns about the outer (U) or inner (IMU x) "
                                 "gimbal axis") from None
    elif turntable is None:
        turntable = timeline.turntable
    dt = scenario.dt
    n = int(round(duration * scenario.rate_hz))
    if n <= 0:
        raise ValueError(f"duration {duration} s gives no samples at {scenario.rate_hz} Hz")
    if timing is not None:
        try:
            timing.check(dt)
        except ValueError as exc:
            raise InputError(str(exc), source=getattr(inst, "source", None), key="timing.jitter",
                             fix=f"give a jitter below {dt:g} s, or a lower sample rate") from None
    site = scenario.site
    mat_nb = np.asarray(scenario.mat_nb, dtype=float)
    if isinstance(base, MooredMotion):
        base = base.with_mean(scenario.mat_nb)          # about the scenario's heading unless it has its own
    if isinstance(base, StaticBase):
        mat_nb, base = np.asarray(base.mat_nb, dtype=float), None
    elif isinstance(base, TurntableBase) and base.still:
        mat_nb, base = base.mat_nb0, None
    general = base is not None or timeline.profile_index is not None
    if base is not None:
        at0 = base.attitude(np.zeros(1)) if hasattr(base, "attitude") else base.state(np.zeros(1)).mat_nb
        mat_nb = np.asarray(at0[0], dtype=float)
        lever = np.asarray(base.lever_b, dtype=float).reshape(3)
    else:
        lever = np.zeros(3)
    mat_bn = mat_nb.T
    field_n = scenario.field_n() if field_n is None else np.asarray(field_n, dtype=float)
    g_n = site.g_n
    vecs_b = np.stack([mat_bn @ site.w_ie_n, mat_bn @ (-g_n), mat_bn @ field_n,
                       mat_bn @ (g_n / np.linalg.norm(g_n))])
    q_nb = mat_to_quat(mat_nb)
    gm = errors.gyro_matrix
    am = errors.accel_matrix
    tau_c = 0.0 if errors.thermal_tau <= 0 else errors.thermal_tau
    decay = math.exp(-dt / tau_c) if tau_c > 0 else 0.0
    mat_bs0 = timeline.mat_bs0[0]
    tau_state = (mat_bs0.T @ vecs_b[3]).copy()          # settled in the start attitude
    tau_start = tau_state.copy()
    field_b = getattr(timeline, "field_b", None)
    if not general:
        coef, gim = _segment_coefficients(timeline, vecs_b)
        if field_b is not None:        # applied (coil) field per segment, base frame, added to B
            coef[:, 2] += _segment_coefficients(timeline, [np.asarray(field_b, dtype=float)])[0][:, 0]
        # a scheme visits few attitudes: convert each distinct one (bit pattern) once
        mats = np.ascontiguousarray(timeline.mat_bs0, dtype=float)
        _, first, inv = np.unique(mats.reshape(len(mats), 9).view(np.dtype((np.void, 72))).ravel(),
                                  return_index=True, return_inverse=True)
        q_seg = np.ascontiguousarray(mat_to_quat(mats[first])[inv.ravel()])
    seg_state = np.zeros(1, dtype=np.int64)
    seg_labels = timeline.label.astype(np.int8)
    seg_turn = timeline.turn.astype(np.int16)
    # one stream per sensor triad, so the realisation does not depend on the chunk size
    # (each stream a kernel draws from goes in as its PCG64 state, rins_cal.pcg: numpy's numbers,
    # the draws inlined)
    rng_g = pcg.stream(run_rng(scenario.seed, run, NOISE_STREAM))
    rng_a = pcg.stream(run_rng(scenario.seed, run, NOISE_STREAM + 1))
    # bias instability and rate random walk (rins_cal.processes): the turn-on Gauss-Markov state
    # is drawn from its own stream, the outputs in the innovations form from the white noise's
    proc_g = TriadProcess.of(errors.gyro_bi_sigma, errors.gyro_bi_tau, errors.gyro_rrw, errors.gyro_quantum, dt)
    proc_a = TriadProcess.of(errors.accel_bi_sigma, errors.accel_bi_tau, errors.accel_rrw, errors.accel_quantum, dt)
    sg = errors.gyro_arw * math.sqrt(dt)
    sa = errors.accel_vrw * math.sqrt(dt)
    triads = []
    for proc, sigma, white, rng_w, (name, quantiser) in (
            (proc_g, errors.gyro_bi_sigma, sg, rng_g, ("gyro", errors.gyro_quantiser)),
            (proc_a, errors.accel_bi_sigma, sa, rng_a, ("accel", errors.accel_quantiser))):
        st = ProcessState()
        if proc.gm[1] > 0:
            st.gm = sigma * run_rng(scenario.seed, run, STREAMS[f"{name}_gauss_markov"]).standard_normal(3)
            st.xhat[:, 0] = st.gm                              # stationary start, known to the recursion
        if proc.quantum > 0:
            st.remainder = proc.quantum * run_rng(scenario.seed, run, STREAMS[f"{name}_quantiser_phase"]).random(3)
        triads.append(_Triad(proc, st, proc.innovations(white), rng_w, quantiser == "dithered",
                             pcg.stream(run_rng(scenario.seed, run, STREAMS[f"{name}_dither"])), st.gm.copy(),
                             st.remainder.copy()))
    # a triad with processes or a quantiser is finished by rins_cal.processes (its white noise
    # too); the ideal kernels then draw none for it
    if triads[0].finishes:
        sg = 0.0
    if triads[1].finishes:
        sa = 0.0
    n_threads = default_threads() if threads is None else int(threads)
    if turntable is not None and turntable.encoder:
        enc_tabs = _phase_tables(timeline)
        rng_enc = pcg.stream(run_rng(scenario.seed, run, STREAMS["encoder_noise"]))
        enc_state = np.zeros(1, dtype=np.int64)
        enc_args = (dt, timeline.t0, timeline.gimbal0, timeline.gimbal_axis, timeline.gimbal_sign, *enc_tabs,
                    timeline.rate, np.asarray(turntable.encoder_offset, dtype=float), turntable.encoder_noise,
                    rng_enc, 2 * math.pi / max(turntable.encoder_counts, 1) if turntable.encoder_counts else 0.0,
                    turntable.encoder_counts)
    tstate = None
    if timing is not None and timing.active:
        tstate = TimingState(timing, dt, pcg.stream(run_rng(scenario.seed, run, STREAMS["time_stamp_jitter"])),
                             run_rng(scenario.seed, run, STREAMS["dropped_samples"]))
    # the paper's thermal reading (rins_cal.thermal_paper): a per-sample term added outside the kernel
    paper = PaperThermal(errors.thermal, errors.thermal_tau, dt, mat_nb @ mat_bs0) \
        if getattr(errors, "thermal_reading", "lag") == "paper" else None
    g_th = np.zeros((3, 3)) if paper is not None else errors.thermal
    # the outputs, in memory a dropped result held before (rins_cal.buffers: a Monte Carlo loop
    # pays the kernel's zeroing of fresh pages once); both paths write every row they return
    dth, dvo, q = POOL.empty((n, 3)), POOL.empty((n, 3)), POOL.empty((n, 4))
    lab, turn = POOL.empty(n, dtype=np.int8), POOL.empty(n, dtype=np.int16)
    encoder = POOL.empty((n, 2)) if turntable is not None and turntable.encoder else None
    t_stamp = POOL.empty(n) if tstate is not None else None
    def make_meta():
        # the run's metadata, made while the second thread starts on the chains
        meta = {
            "site": {"lat": site.lat, "lon": site.lon, "alt": site.alt},
            "date": scenario.date.isoformat(),
            "rate_hz": scenario.rate_hz,
            "duration": duration,
            "scenario": scenario.name,
            "scheme": {"name": scenario.scheme.name, "source": provenance(scenario.scheme.source),
                       "turns": [[t.axis, t.angle, t.rate, t.stop] for t in scenario.scheme.turns],
                       "frame": scenario.scheme.frame, "start_stop": scenario.scheme.start_stop},
            "stop_attitudes": [np.asarray(mm).tolist() for mm in timeline.stop_mats],
            "seed": scenario.seed,
            "run": run,
            "noise_stream": NOISE_STREAM,
            "truth": {
                "errors": errors.to_dict(),
                "mat_nb": mat_nb.tolist(),
                "q_ns0": mat_to_quat(mat_nb @ mat_bs0).tolist(),
                "field_n": field_n.tolist(),
                "g": site.g,
                "thermal_state0": tau_start.tolist(),
            },
            "segments": {"t0": timeline.t0.tolist(), "duration": timeline.duration.tolist(),
                         "axis_b": timeline.axis_b.tolist(), "rate": timeline.rate.tolist(),
                         "kind": timeline.kind.tolist(), "turn": timeline.turn.tolist(),
                         "label": timeline.label.tolist(), "mat_bs0": timeline.mat_bs0.tolist()},
        }
        if any(tr.proc.active or tr.proc.quantum > 0 for tr in triads):
            # the realisation's start state of the processes (the rest follows from the streams)
            meta["noise_streams"] = dict(STREAMS)
            meta["truth"]["process_state0"] = {
                name: {"gauss_markov": tr.gm0.tolist(), "quantiser_remainder": tr.remainder0.tolist()}
                for name, tr in zip(("gyro", "accel"), triads)}
            meta["truth"]["process_realisation"] = (
                "innovations form: the outputs' exact law given the turn-on state, one normal a sample and axis "
                "(rins_cal.processes)")
        if field_b is not None:
            meta["segments"]["field_b"] = np.asarray(field_b, dtype=float).tolist()
        if turntable is not None and not turntable.ideal:
            meta["turntable"] = turntable.to_dict()
            if timeline.profiles:
                meta["segments"]["profile"] = np.asarray(timeline.profile_index).tolist()
                meta["turn_profiles"] = [{"t": p.t.tolist(), "coef": p.coef.tolist(), "duration": p.duration,
                                          "angle": p.angle} for p in timeline.profiles]
            if timeline.gimbal0 is not None:
                meta["segments"]["gimbal0"] = timeline.gimbal0.tolist()
                meta["segments"]["gimbal_axis"] = timeline.gimbal_axis.tolist()
        if isinstance(base, MooredMotion):
            meta["motion"] = base.to_dict()                 # what the navigator reads (rins_cal.moored.motion_from_meta)
            meta["truth"]["frame"] = "local level (ENU) at the IMU centre"
        if base is not None:
            meta["base"] = base.to_dict() if hasattr(base, "to_dict") else {"kind": type(base).__name__,
                                                                            "lever_b": lever.tolist()}
        if tstate is not None:
            meta["timing"] = {**timing.to_dict(), "n_nominal": n, "n_dropped": tstate.n_dropped}
        if encoder is not None:
            meta["encoder"] = {"channels": ["outer", "inner"], "unit": "rad", "at": "end of the sample interval"}
        return meta

    # the lost samples, drawn up front (their own stream; the numbers TimingState.chunk_into
    # finds chunk by chunk): each path writes the kept samples to their final rows
    drops = tstate.losses(n) if tstate is not None and timing.drop_rate > 0 else np.zeros(0, dtype=np.int64)
    if general:
        # ---- the quadrature path as chains of steps (_Chains), each step taken by whichever
        # thread is free: the step's preparation in order ("p"), the two halves of its ideal
        # increments ("k1", "k2": QuadraturePath.parts, into a ring of GENERAL_RING buffers),
        # the gyro's errors, processes and quantiser ("g", after both halves), the
        # accelerometer's ("a"), the encoder ("e"), the time stamps ("t") and, where samples are
        # lost, the copy of the step's attitudes and labels to their rows ("o"). Every stream is drawn in order by one chain, so the data do not
        # depend on the threads or on who ran what
        step = min(chunk, SCHED_STEP)
        bounds = QuadraturePath.chunks(n, step)
        ring = min(GENERAL_RING, len(bounds))
        integs = [POOL.empty((step, 4, 3)) for _ in range(ring)]
        qpath = QuadraturePath(timeline, _phase_tables(timeline), base, vecs_b, mat_nb, lever, site, field_n, dt,
                               step, 1)
        slot = {k0: i % ring for i, (k0, _) in enumerate(bounds)}
        # each writer puts a step's samples in their final rows, piece by piece (_pieces)
        lost = len(drops) > 0
        if lost:
            # the ideal attitudes and labels go to the ring first, "o" moves the kept ones
            rq = [(POOL.empty((step, 4)), POOL.empty(step, dtype=np.int8), POOL.empty(step, dtype=np.int16))
                  for _ in range(ring)]
        finish = any(tr.finishes for tr in triads)
        fused = paper is None and finish
        tg, ta_ = triads

        halves = {}

        def prepare_step(k0, m):
            # in order: what the step's ideal increments need from the ones before (the block
            # anchors); its halves go to "k1" and "k2", which may run side by side
            sl = slice(k0, k0 + m)
            outs = [x[:m] for x in rq[slot[k0]]] if lost else (q[sl], lab[sl], turn[sl])
            halves[k0] = qpath.parts(k0, m, integs[slot[k0]][:m], *outs)

        def half_step(i):
            def run(k0, m):
                part = halves[k0]
                if i < len(part):
                    part[i]()
            return run

        def gyro_step(k0, m):
            integ = integs[slot[k0]]
            inc = None
            if paper is not None:
                inc = paper.increments(rq[slot[k0]][0][:m] if lost else q[k0:k0 + m])
            for a_, b_, o in _pieces(k0, m, drops):
                r, rows, j = b_ - a_, slice(o, o + b_ - a_), a_ - k0
                if fused:
                    # the triads share nothing: the gyro's errors, processes and quantiser here,
                    # the accelerometer's in their own chain
                    gyro_errors_kernel(r, dt, integ[j:j + r], gm, errors.gyro_bias, errors.magnetic, g_th, tau_state,
                                       decay, tau_c, rng_g, sg, dth[rows], tg.finishes, *tg.kernel_args[1:])
                    continue
                errors_kernel(r, dt, integ[j:j + r], gm, errors.gyro_bias, errors.magnetic, g_th, tau_state, decay,
                              tau_c, am, errors.accel_bias, rng_g, sg, rng_a, sa, dth[rows], dvo[rows])
                if inc is not None:
                    dth[rows] += inc[j:j + r]
                if finish:
                    _finish(tg, ta_, dth[rows], dvo[rows])

        def accel_step(k0, m):
            integ = integs[slot[k0]]
            for a_, b_, o in _pieces(k0, m, drops):
                r, j = b_ - a_, a_ - k0
                accel_errors_kernel(r, dt, integ[j:j + r], am, errors.accel_bias, rng_a, sa, dvo[o:o + r],
                                    ta_.finishes, *ta_.kernel_args[1:])

        def encoder_step(k0, m):
            for a_, b_, o in _pieces(k0, m, drops):
                encoder_kernel(a_, *enc_args, encoder[o:o + b_ - a_], enc_state)

        def stamp_step(k0, m):
            for a_, b_, o in _pieces(k0, m, drops):
                _stamps(a_, dt, timing.jitter, tstate.rng_jitter, t_stamp[o:o + b_ - a_])

        def copy_step(k0, m):
            src = rq[slot[k0]]
            for a_, b_, o in _pieces(k0, m, drops):
                for x, y in zip(src, (q, lab, turn)):
                    y[o:o + b_ - a_] = x[a_ - k0:b_ - k0]

        chains = {"p": prepare_step, "k1": half_step(0), "k2": half_step(1), "g": gyro_step}
        readers = ["g"]
        if fused:
            chains["a"] = accel_step
            readers.append("a")
        if lost:
            chains["o"] = copy_step
            readers.append("o")
        # a ring slot is free again once every chain reading it is done with it
        ideal = [("k1", 0), ("k2", 0)]
        after = {"k1": [("p", 0)], "k2": [("p", 0)], "p": [(c, -ring) for c in readers]}
        after.update({c: ideal for c in readers})
        if encoder is not None:
            chains["e"] = encoder_step
        if tstate is not None:
            chains["t"] = stamp_step
        sched = _Chains(chains, n, step, GENERAL_COST, bounds=bounds, after=after)
        try:
            meta = _run_chains(sched, n_threads, progress, make_meta)
        finally:
            qpath.close()
    else:
        # ---- the closed form: two lanes that share nothing, so they run side by side without
        # waiting for each other: the gyro lane (ideal angle increments, attitude, the gyro's
        # noise, processes, quantiser, the time stamps) on the main thread, the accelerometer lane
        # (ideal velocity increments, labels, the accelerometer's noise, processes, quantiser,
        # the encoder) on the second. Each stream is drawn in order by one lane, the lost samples
        # up front, so the data do not depend on the threads
        # each lane writes a step's samples k0 .. k0+m-1 from row o0 = k0 - (losses before k0) and
        # closes the step's gaps; the rows beyond are the next steps' (one lane writes each array)
        step = min(chunk, LANE_STEP)
        if paper is not None and not (any(tr.finishes for tr in triads) or encoder is not None or tstate is not None):
            step = chunk        # its cumulative sums as before (the same numbers to the last bit)
        axes = np.ascontiguousarray(timeline.axis_b)
        tg, ta_ = triads
        seg_a = np.zeros(1, dtype=np.int64)
        tt = _turn_tables(timeline, dt)
        lin_g, lin_a = _turn_linear(coef, gim, tt, dt, gm, errors.gyro_bias, errors.magnetic, am, errors.accel_bias,
                                    q_seg, q_nb, axes)
        phase_g, phase_a = np.zeros(4), np.zeros(4)
        iphase_g, iphase_a = np.full(2, -2, dtype=np.int64), np.full(2, -2, dtype=np.int64)

        if paper is None:
            # three chains of steps (the gyro run: ideal part, triad, stamps; the accelerometer run;
            # the encoder), each run in order by whichever thread is free (_Chains): every stream
            # is drawn in order, and a thread the machine does not give a core leaves its work to
            # the other instead of holding it up
            step = SCHED_STEP if progress is None else min(SCHED_STEP, PROGRESS_STEP)
            t_out = t_stamp if t_stamp is not None else np.zeros(1)
            jit, rng_j = (timing.jitter, tstate.rng_jitter) if t_stamp is not None else (0.0, rng_g)
            rows = {"g": 0, "a": 0, "e": 0}

            def gyro_lane(k0, m):
                rows["g"] = _gyro_run(k0, m, rows["g"], drops, dt, timeline.t0, timeline.duration, timeline.rate,
                                      coef, gim, q_seg, q_nb, axes, gm, errors.gyro_bias, errors.magnetic, g_th,
                                      tau_state, decay, tau_c, rng_g, sg, tt, lin_g, phase_g, iphase_g, seg_state,
                                      tg.finishes, tg.kernel_args, t_stamp is not None, jit, rng_j, dth, q, t_out)

            def accel_lane(k0, m):
                rows["a"] = _accel_run(k0, m, rows["a"], drops, dt, timeline.t0, timeline.duration, timeline.rate,
                                       coef, gim, am, errors.accel_bias, rng_a, sa, tt, lin_a, phase_a, iphase_a,
                                       seg_labels, seg_turn, seg_a, ta_.finishes, ta_.kernel_args, dvo, lab, turn)

            def encoder_step(k0, m):
                rows["e"] = _encoder_run(k0, m, rows["e"], drops, enc_args, enc_state, encoder)

            chains = {"g": gyro_lane, "a": accel_lane}
            if encoder is not None:
                chains["e"] = encoder_step
        else:
            # the paper's thermal reading adds its numpy term between the ideal part and the triad:
            # the steps in Python (its cumulative sums step by step, as before)
            no_gains = np.zeros((1, 3))
            def gyro_lane(k0, m):
                o0 = k0 - int(np.searchsorted(drops, k0))
                sd, sq = dth[o0:o0 + m], q[o0:o0 + m]
                _gyro_lane(k0, m, dt, timeline.t0, timeline.duration, timeline.rate, coef, gim, q_seg, q_nb, axes,
                           gm, errors.gyro_bias, errors.magnetic, g_th, tau_state, decay, tau_c, rng_g, sg, tt,
                           lin_g, phase_g, iphase_g, sd, sq, seg_state, False, tg.state.cov, tg.coef, no_gains)
                sd += paper.increments(sq)
                if tg.finishes:
                    triad_kernel(sd, *tg.kernel_args)
                if t_stamp is not None:              # here, not in the accelerometer lane: the lanes' loads balance
                    _stamps(k0, dt, timing.jitter, tstate.rng_jitter, t_stamp[o0:o0 + m])
                _close_gaps([a for a in (dth, q, t_stamp) if a is not None], o0, k0, m, drops)

            def accel_lane(k0, m):
                o0 = k0 - int(np.searchsorted(drops, k0))
                rows = slice(o0, o0 + m)
                _accel_lane(k0, m, dt, timeline.t0, timeline.duration, timeline.rate, coef, gim, am, errors.accel_bias,
                            rng_a, sa, tt, lin_a, phase_a, iphase_a, seg_labels, seg_turn, dvo[rows], lab[rows],
                            turn[rows], seg_a, False, ta_.state.cov, ta_.coef, no_gains)
                if ta_.finishes:
                    triad_kernel(dvo[rows], *ta_.kernel_args)
                if encoder is not None:
                    encoder_kernel(k0, *enc_args, encoder[rows], enc_state)
                _close_gaps([a for a in (dvo, lab, turn, encoder) if a is not None], o0, k0, m, drops)

        if paper is None:
            meta = _run_chains(_Chains(chains, n, step, CHAIN_COST), n_threads, progress, make_meta)
        else:
            pool = _side_pool() if n_threads > 1 else None

            def accel_all():
                for k0 in range(0, n, step):
                    accel_lane(k0, min(step, n - k0))

            side = pool.submit(accel_all) if pool is not None else None
            meta = make_meta()
            for k0 in range(0, n, step):
                m = min(step, n - k0)
                gyro_lane(k0, m)
                if side is None:
                    accel_lane(k0, m)
                if progress is not None and k0 > 0:
                    progress(k0, n)
            if side is not None:
                side.result()
    if len(drops):
        kept = n - len(drops)
        dth, dvo, q, lab, turn, t_stamp = (a[:kept] for a in (dth, dvo, q, lab, turn, t_stamp))
        if encoder is not None:
            encoder = encoder[:kept]
    if progress is not None:
        progress(n, n)
    t_out = t_stamp if tstate is not None else None
    return ImuData(dth, dvo, q, lab, turn, scenario.rate_hz, meta, t_stamp=t_out, encoder=encoder)
