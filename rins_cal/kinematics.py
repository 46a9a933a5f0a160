"""The simulator's general path: increments of a ramped gimbal on any moving base.

The constant-rate closed form of :mod:`rins_cal.simulate` covers a static base and
constant-rate turns. Everything else comes here: ramped (trapezoidal, jerk-limited)
turns and any :class:`rins_cal.motion.BaseMotion` (a wobbling turntable base, a rolling
ship) with its lever arm. It is the one moving-base path: ``rins-cal simulate --motion``
and :func:`rins_cal.moving_truth.simulate_moving` call it.

**Frame of the truth**: the local level (ENU) at the IMU centre's current position, the
frame the strapdown mechanises in; the base attitude ``mat_nb(t)`` is relative to it. Per
sample interval ``[ta, tb]``:

    dtheta = Int w_is_s dt,   w_is_s = mat_sb(t) w_ib_b(t) + w_bs_s(t),
    w_ib_b = mat_bn (w_ie + w_en) + w_nb_b,
    dv     = Int mat_sb(t) f_b(t) dt,   f_b = mat_bn (v_n' + (2 w_ie + w_en) x v_n - g_n(lat, h))

for the IMU centre at ``p = p_c + mat_nb r`` (p_c the motion centre's displacement from the
site, r the lever arm in b), at the geodetic position ``lat = lat0 + p_N / M0``,
``lon = lon0 + p_E / (N0 cos lat0)``, ``h = h0 + p_U`` (``M0``, ``N0`` the radii plus height
at the site), with the local-level velocity ``v_n = (lon' (N + h) cos lat, lat' (M + h), h')``
and its exact derivative, the Earth rate at the current latitude, the transport rate
``w_en = (-lat', lon' cos lat, lon' sin lat)`` and Somigliana gravity at (lat, h)
(:func:`base_vectors_kernel`). The same definitions as :mod:`rins_cal.moving_truth` (the
independent numpy version, and the navigator's reference track). A base that does not
translate and has no lever arm stays at the site: the static physics exactly.

The interval is cut at every segment boundary and every phase boundary of a turn profile
(where the angular acceleration or jerk jumps), and each piece is integrated by 3-point
Gauss-Legendre quadrature: exact for polynomials of degree 5, so for the gimbal rate of
any profile; for the rotating vectors the error over a piece of length h is
``h^7 f^(6) / 2016000`` (f the integrand): for a rate w about ``(w h)^6 / 2e6`` of the
integrand, 1e-24 for 6 deg/s at 100 Hz, below 1e-21 m/s for a ship rolling 5 deg at 8 s
(checked against ``solve_ivp`` and 20-point Gauss-Legendre at 20 Hz to 1e-15,
``tests/test_turntable.py``). The attitude at the end of each interval is the exact one.

Kernels. A moored ship (:class:`rins_cal.moored.MooredMotion`) and a turntable base
(:class:`rins_cal.turntable.TurntableBase`) take :func:`cheb_kernel`, the block Chebyshev
path. The base-frame vectors ``x_b(t) = (w_ib_b, f_b, B_b, u_b)`` and the base attitude depend
on the base motion only, and are entire functions of time whose spectrum is the waves'
frequencies and their combinations: on blocks of S samples (aligned to the run, not to the
chunks) the exact physics above is evaluated at N Chebyshev points of the second kind
(:func:`_cheb_block`, the channels by the block phasors below), and a sample's integrals and
end attitude come from the degree N-1 interpolant. Inside a stop, a constant-rate turn or one
phase of a ramped turn (the gimbal angle a cubic in t there, continued over the block) the
whole integrand in s (the gimbal applied at the N points, :func:`_to_s_frame`) is interpolated:
the block's integrals and attitudes are fixed linear maps of the node values (the integrals of
the Lagrange basis over each sample, its values at each sample end), taken in mirror pairs
(sample r and S-1-r: the node values folded into even and odd parts about the block's centre,
:func:`_fold`, half the multiplications; four BLAS products of the same shapes every block),
the samples of a block written in one run; the samples a segment or phase boundary cuts (and
the last of each ramp, whose end attitude is the commanded one exactly) are the direct
kernel's (:func:`quadrature_kernel`, run by run, bit-identical to it). The block and degree
are chosen from the motion's amplitudes and frequencies (and the gimbal's rate, or its ramps'
phases) by an a-priori bound of the interpolation error (:func:`chebyshev_bound`: Trefethen's
theorem on the Bernstein ellipse, below 2^-53 relative, :func:`chebyshev_plan`); a base too fast for it
at the sample rate takes :func:`quadrature_kernel`. The bound's maximum on the ellipse is
pessimistic by several degrees, the more the longer the block: each block length's a-priori
count is lowered to what the run's own functions need (:func:`probe_degree`: their Chebyshev
coefficients at the a-priori points on probe blocks of each kind of segment and ramp phase,
:func:`probe_kernel`, read down to their rounding and their decay continued to 2^-53), never
raised. The exact physics runs at 0.06 points a sample instead of 4.3 (moored-5deg-8s at
100 Hz: 25 points a block of 400 samples; 23 a block of 200 by the bound alone); against
the direct kernel 1e-15 of the integrals' size in the stops,
1e-14 in the turns 300 s into a run (the two paths' roundings of the time in the turn angle:
they grow as ulp(t), 5e-13 at 8 h, alike in both; in a ramp the gimbal's rate carries ulp(t)
times the angular acceleration too), the attitudes to 1e-14 (``tests/test_moored.py``,
``tests/test_turntable.py``).

A static base (and ``method="direct"``) takes :func:`quadrature_kernel`: one pass a
sample, the base state at each node by block phasors (no sine per sinusoid and node), its
base-frame vectors, the gimbal rotation and the end attitude computed where they are used,
nothing stored per node. Any other base motion takes the node arrays: :func:`nodes_kernel`
(the nodes), its ``state`` at them, :func:`base_vectors_kernel` (the physics above),
:func:`ideal_kernel` (the gimbal and the quadrature); the two agree to round-off
(``tests/test_moored.py``). :func:`errors_kernel` applies the sensor errors in sample order.
The kinematic kernels compute every sample alone and release the GIL:
:class:`QuadraturePath` runs them on two halves of a chunk (``threads`` 2, or
:meth:`QuadraturePath.parts` for a caller that schedules them itself), and the data do
not depend on the number of threads (numba's ``prange`` would do the same but triples the
compile time). In the hot loop no array is rebound or passed through a branchy inline
helper: numba's reference counts then stay out of it (atomic operations on arrays both
threads share cost more than the arithmetic). The large helpers (:func:`_channels`, the
channel-to-state formulas, :func:`_vectors_of`) are inlined into the one-pass and the block
kernels (a call passing arrays costs atomic reference counts on each: in the direct kernel
0.3 us a sample, a fifth of it), for the same numbers (bit-identical); the kernels compile
in about 45 s CPU on a cold cache instead of 30.
"""
from __future__ import annotations

import functools
import hashlib
import math
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from .jit import numba
from .pcg import fill
from . import earth
from .rotation import mat_to_quat
from .processes import innovation_step, triad_kernel, triad_kernel_gains

__all__ = ["GL_X", "GL_W", "node_capacity", "nodes_kernel", "base_vectors_kernel", "ideal_kernel",
           "errors_kernel", "quadrature_kernel", "cheb_kernel", "chebyshev_plan", "chebyshev_bound", "QuadraturePath",
           "PHASOR_BLOCK", "CHEB_TOL"]

GL_X = np.array([-math.sqrt(0.6), 0.0, math.sqrt(0.6)])
GL_W = np.array([5.0 / 9.0, 8.0 / 9.0, 5.0 / 9.0])


def node_capacity(m: int, t_lo: float, t_hi: float, boundaries: np.ndarray) -> int:
    """Upper bound on the nodes of ``m`` samples in ``[t_lo, t_hi]`` given every boundary time."""
    n_b = np.searchsorted(boundaries, t_hi, side="right") - np.searchsorted(boundaries, t_lo, side="left")
    return 3 * (m + int(n_b) + 1)


@numba.njit(cache=True, nogil=True, inline="always")
def _phase_of(tau, p, ph_start, ph_n, ph_t):
    i = ph_start[p]
    last = ph_start[p] + ph_n[p] - 1
    while i < last and ph_t[i + 1] <= tau:
        i += 1
    return i


@numba.njit(cache=True, nogil=True, inline="always")
def _piece(seg, ph, t, ta, tb, dt, t0s, durs, prof_idx, ph_start, ph_n, ph_t):
    """The piece ``[t, t_hi]`` of the sample ``[ta, tb]`` inside segment ``seg`` and its phase
    ``ph`` (-1: not in a ramped turn): ``(t_hi, h, cut_phase)``, h its length (dt exactly for a
    whole sample: tb - ta loses digits late in a run), cut_phase whether a phase boundary ends
    it. The arrays are read in one straight block (numba then drops their reference counts)."""
    p = max(prof_idx[seg], 0)
    last_ph = ph_start[p] + ph_n[p] - 1
    s_end = t0s[seg] + durs[seg]
    bnd = t0s[seg] + ph_t[min(max(ph, 0) + 1, ph_t.shape[0] - 1)]
    lim = s_end if seg + 1 < t0s.shape[0] else 1e300
    cut_phase = False
    if 0 <= ph < last_ph and bnd < lim:
        lim = bnd
        cut_phase = True
    t_hi = lim
    h = lim - t
    if tb <= lim:
        t_hi = tb
        h = dt if t == ta else tb - t
    return t_hi, h, cut_phase


@numba.njit(cache=True, nogil=True, inline="always")
def _next_piece(seg, ph, cut_phase, nseg, kinds, prof_idx, ph_start):
    """Segment and phase of the piece after one ending at a phase boundary (``cut_phase``) or
    at a segment end: ``(seg, ph, past_the_last_segment)``. Arrays read in one straight block."""
    nxt = min(seg + 1, nseg - 1)
    p = prof_idx[nxt]
    pf = ph_start[max(p, 0)]
    ph_first = pf if kinds[nxt] != 0 and p >= 0 else -1
    past = False
    if cut_phase:
        ph += 1
    elif seg + 1 >= nseg:
        past = True
    else:
        seg = nxt
        ph = ph_first
    return seg, ph, past


@numba.njit(cache=True, nogil=True)
def nodes_kernel(k0, m, dt, t0s, durs, kinds, prof_idx, ph_start, ph_n, ph_t, gl_x, gl_w,
                 nodes_t, nodes_w, nodes_seg, nodes_ph, node_ptr, seg_first, seg_state):
    """Quadrature nodes of samples k0 .. k0+m-1: times, weights (s), segment and phase
    (-1: not in a ramped turn) of each; ``node_ptr[j]:node_ptr[j+1]`` are sample j's."""
    nseg = t0s.shape[0]
    seg = seg_state[0]
    nn = 0
    for j in range(m):
        k = k0 + j
        ta = k * dt
        tb = (k + 1) * dt
        node_ptr[j] = nn
        while seg + 1 < nseg and t0s[seg + 1] <= ta:
            seg += 1
        seg_first[j] = seg
        t = ta
        ph = -1
        if kinds[seg] != 0 and prof_idx[seg] >= 0:
            ph = _phase_of(t - t0s[seg], prof_idx[seg], ph_start, ph_n, ph_t)
        while True:
            t_hi, h, cut_phase = _piece(seg, ph, t, ta, tb, dt, t0s, durs, prof_idx, ph_start, ph_n, ph_t)
            if h > 0.0:
                half = 0.5 * h
                mid = t + half
                for q in range(gl_x.shape[0]):
                    nodes_t[nn] = mid + gl_x[q] * half
                    nodes_w[nn] = gl_w[q] * half
                    nodes_seg[nn] = seg
                    nodes_ph[nn] = ph
                    nn += 1
            if t_hi >= tb:
                break
            t = t_hi
            seg, ph, past = _next_piece(seg, ph, cut_phase, nseg, kinds, prof_idx, ph_start)
            if past:
                break
        node_ptr[j + 1] = nn
    seg_state[0] = seg
    return nn


@numba.njit(cache=True, nogil=True, inline="always")
def _turn_angle(kind, p, tau, rate, dur, angle, tph, c0, c1, c2, c3):
    """(theta, theta') at ``tau`` into a segment: 0 in a stop (kind 0), ``rate tau`` at a
    constant rate (p < 0), the phase polynomial ``c`` from ``tph`` in a ramped turn, the turn's
    angle after its profile ends (``tau >= dur``). Scalars only."""
    th = 0.0
    dth = 0.0
    if kind != 0:
        if p < 0:
            th = rate * tau
            dth = rate
        elif tau >= dur:
            th = angle
        else:
            x = tau - tph
            th = c0 + x * (c1 + x * (c2 + x * c3))
            dth = c1 + x * (2.0 * c2 + 3.0 * x * c3)
    return th, dth


@numba.njit(cache=True, nogil=True, inline="always")
def _angle(seg, ph, t, t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur, prof_angle):
    """(theta, theta') of the turn of segment ``seg`` at time t (0, 0 in a stop). The arrays
    are read in one straight block (numba then pairs and drops their reference counts)."""
    p = prof_idx[seg]
    pp = max(p, 0)
    q = max(ph, 0)
    return _turn_angle(kinds[seg], p, t - t0s[seg], rates[seg], prof_dur[pp], prof_angle[pp], ph_t[q],
                       ph_c[q, 0], ph_c[q, 1], ph_c[q, 2], ph_c[q, 3])


@numba.njit(cache=True, nogil=True, inline="always")
def _quat(ms, i, qa, j):
    """``qa[j]``: the unit quaternion (w, x, y, z), w >= 0, of the rotation matrix ``ms[i]``
    (Shepperd). The arrays are read and written in straight blocks, the branches work on
    scalars (numba then drops the arrays' reference counts)."""
    m00 = ms[i, 0, 0]; m01 = ms[i, 0, 1]; m02 = ms[i, 0, 2]
    m10 = ms[i, 1, 0]; m11 = ms[i, 1, 1]; m12 = ms[i, 1, 2]
    m20 = ms[i, 2, 0]; m21 = ms[i, 2, 1]; m22 = ms[i, 2, 2]
    tr = m00 + m11 + m22
    if tr >= m00 and tr >= m11 and tr >= m22:
        s = math.sqrt(1.0 + tr) * 2.0
        q0 = 0.25 * s; q1 = (m21 - m12) / s; q2 = (m02 - m20) / s; q3 = (m10 - m01) / s
    elif m00 >= m11 and m00 >= m22:
        s = math.sqrt(1.0 + m00 - m11 - m22) * 2.0
        q0 = (m21 - m12) / s; q1 = 0.25 * s; q2 = (m01 + m10) / s; q3 = (m02 + m20) / s
    elif m11 >= m22:
        s = math.sqrt(1.0 + m11 - m00 - m22) * 2.0
        q0 = (m02 - m20) / s; q1 = (m01 + m10) / s; q2 = 0.25 * s; q3 = (m12 + m21) / s
    else:
        s = math.sqrt(1.0 + m22 - m00 - m11) * 2.0
        q0 = (m10 - m01) / s; q1 = (m02 + m20) / s; q2 = (m12 + m21) / s; q3 = 0.25 * s
    sg = -1.0 if q0 < 0 else 1.0
    f = sg / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    qa[j, 0] = q0 * f
    qa[j, 1] = q1 * f
    qa[j, 2] = q2 * f
    qa[j, 3] = q3 * f


# WGS-84 constants of rins_cal.earth, as plain floats for the kernels
_A = earth.A
_E2 = earth.E2
_F = earth.F
_M = earth._M
_RATE = earth.RATE
_GE = earth.GAMMA_E
_KS = earth.K_SOMIGLIANA


@numba.njit(cache=True, nogil=True)
def _vectors_of(b_mat, b_w, b_dw, b_pos, b_vel, b_acc, i, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n,
                out, o):
    """:func:`base_vectors_kernel` for the base state ``b_*[i]`` into ``out[o]``."""
    w0 = b_w[i, 0]
    w1 = b_w[i, 1]
    w2 = b_w[i, 2]
    r0 = lever[0]
    r1 = lever[1]
    r2 = lever[2]
    wr0 = w1 * r2 - w2 * r1
    wr1 = w2 * r0 - w0 * r2
    wr2 = w0 * r1 - w1 * r0
    l0 = b_dw[i, 1] * r2 - b_dw[i, 2] * r1 + w1 * wr2 - w2 * wr1
    l1 = b_dw[i, 2] * r0 - b_dw[i, 0] * r2 + w2 * wr0 - w0 * wr2
    l2 = b_dw[i, 0] * r1 - b_dw[i, 1] * r0 + w0 * wr1 - w1 * wr0
    pE = b_pos[i, 0] + b_mat[i, 0, 0] * r0 + b_mat[i, 0, 1] * r1 + b_mat[i, 0, 2] * r2
    pN = b_pos[i, 1] + b_mat[i, 1, 0] * r0 + b_mat[i, 1, 1] * r1 + b_mat[i, 1, 2] * r2
    pU = b_pos[i, 2] + b_mat[i, 2, 0] * r0 + b_mat[i, 2, 1] * r1 + b_mat[i, 2, 2] * r2
    vE = b_vel[i, 0] + b_mat[i, 0, 0] * wr0 + b_mat[i, 0, 1] * wr1 + b_mat[i, 0, 2] * wr2
    vN = b_vel[i, 1] + b_mat[i, 1, 0] * wr0 + b_mat[i, 1, 1] * wr1 + b_mat[i, 1, 2] * wr2
    vU = b_vel[i, 2] + b_mat[i, 2, 0] * wr0 + b_mat[i, 2, 1] * wr1 + b_mat[i, 2, 2] * wr2
    aE = b_acc[i, 0] + b_mat[i, 0, 0] * l0 + b_mat[i, 0, 1] * l1 + b_mat[i, 0, 2] * l2
    aN = b_acc[i, 1] + b_mat[i, 1, 0] * l0 + b_mat[i, 1, 1] * l1 + b_mat[i, 1, 2] * l2
    aU = b_acc[i, 2] + b_mat[i, 2, 0] * l0 + b_mat[i, 2, 1] * l1 + b_mat[i, 2, 2] * l2
    im0 = 1.0 / m0                  # loop-invariant: computed once a kernel call
    in0 = 1.0 / n0c0
    d = pN * im0
    h = h0 + pU
    lat_d = vN * im0
    lat_dd = aN * im0
    lon_d = vE * in0
    lon_dd = aE * in0
    if abs(d) < 1e-3:
        d2 = d * d
        sd = d * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)))
        cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0))
        sl = sin0 * cd + cos0 * sd
        cl = cos0 * cd - sin0 * sd
    else:
        sl = math.sin(lat0 + d)
        cl = math.cos(lat0 + d)
    s2 = sl * sl
    wq = 1.0 - _E2 * s2
    rs = 1.0 / math.sqrt(wq)
    rs3 = rs * rs * rs
    rn = _A * rs
    rm = _A * (1.0 - _E2) * rs3
    drn = _A * _E2 * sl * cl * rs3
    drm = 3.0 * _A * (1.0 - _E2) * _E2 * sl * cl * rs3 * rs * rs
    ve = lon_d * (rn + h) * cl
    vn = lat_d * (rm + h)
    dve = lon_dd * (rn + h) * cl + lon_d * (drn * lat_d + vU) * cl - lon_d * (rn + h) * sl * lat_d
    dvn = lat_dd * (rm + h) + lat_d * (drm * lat_d + vU)
    dvu = aU
    g = _GE * (1.0 + _KS * s2) * rs * (1.0 - 2.0 / _A * (1.0 + _F + _M - 2.0 * _F * s2) * h
                                          + 3.0 / (_A * _A) * h * h)
    wie1 = _RATE * cl
    wie2 = _RATE * sl
    wen0 = -lat_d
    wen1 = lon_d * cl
    wen2 = lon_d * sl
    c0 = wen0
    c1 = 2.0 * wie1 + wen1
    c2 = 2.0 * wie2 + wen2
    fE = dve + c1 * vU - c2 * vn
    fN = dvn + c2 * ve - c0 * vU
    fU = dvu + c0 * vn - c1 * ve + g
    wi0 = wen0
    wi1 = wie1 + wen1
    wi2 = wie2 + wen2
    for a in range(3):
        out[o, 0, a] = b_mat[i, 0, a] * wi0 + b_mat[i, 1, a] * wi1 + b_mat[i, 2, a] * wi2 + b_w[i, a]
        out[o, 1, a] = b_mat[i, 0, a] * fE + b_mat[i, 1, a] * fN + b_mat[i, 2, a] * fU
        out[o, 2, a] = b_mat[i, 0, a] * field_n[0] + b_mat[i, 1, a] * field_n[1] + b_mat[i, 2, a] * field_n[2]
        out[o, 3, a] = -b_mat[i, 2, a]


@numba.njit(cache=True, nogil=True)
def base_vectors_kernel(b_mat, b_w, b_dw, b_pos, b_vel, b_acc, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n,
                        out):
    """The base-frame vectors of every node: ``out[i]`` = (w_ib_b, f_b, B_b, u_b), the inertial
    rate of b, the specific force at the IMU centre, the geomagnetic field and the unit
    gravity direction, all in b, for the base state ``b_*[i]`` (attitude relative to the
    local level at the IMU centre, rate and its derivative in b, the motion centre's
    displacement, velocity and acceleration from the site, ENU) and the lever arm.

    The IMU centre is at ``p = p_c + mat_nb r``; its geodetic position is
    ``lat = lat0 + p_N / M0``, ``lon = lon0 + p_E / (N0 cos lat0)``, ``h = h0 + p_U`` (M0, N0 the
    radii at the site; ``n0c0 = N0 cos lat0``), with exact first and second derivatives; the
    local-level velocity ``v_n = (lon' (N + h) cos lat, lat' (M + h), h')`` and its exact
    derivative, the Earth rate at the current latitude, the transport rate
    ``w_en = (-lat', lon' cos lat, lon' sin lat)`` and Somigliana gravity at (lat, h):

        w_ib_b = mat_bn (w_ie + w_en) + w_nb_b,   f_b = mat_bn (v_n' + (2 w_ie + w_en) x v_n - g_n).

    sin/cos of the latitude from those of the site and a series in the offset (exact to
    round-off below 1e-3 rad, 6 km; beyond, libm). Each node is independent: the result
    does not depend on how the nodes are split between threads."""
    for i in range(b_mat.shape[0]):
        _vectors_of(b_mat, b_w, b_dw, b_pos, b_vel, b_acc, i, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n,
                    out, i)


@numba.njit(cache=True, nogil=True)
def ideal_kernel(k0, m, dt, nodes_t, nodes_w, nodes_seg, nodes_ph, node_ptr, seg_first,
                 t0s, kinds, rates, axes, mat_bs0, coil_b, ph_start, ph_n, ph_t, ph_c, prof_idx, prof_dur,
                 prof_angle, moving, vec, e_mat, integ_out, q_out, lab_out, turn_out, seg_labels, seg_turn, scratch):
    """The ideal integrals of samples k0 .. k0+m-1 by quadrature over their nodes:
    ``integ_out[j]`` = (Int w_is_s, Int f_s, Int B_s, Int u_s) over the sample, ``q_out[j]`` the
    exact attitude at its end, its stop label and turn number.

    ``vec[i]`` holds the base-frame vectors of node i (``base_vectors_kernel``), or one row for
    a static base (``moving`` False); ``e_mat`` the base attitude at each sample end (or one
    row); ``scratch`` ``(m, 2, 3, 3)`` working space. In a turn about the base axis a by theta(t), ``mat_sb = mat_s0b R(a, -theta)`` and
    ``R(a, -theta) v = a (a.v) + (v - a (a.v)) cos theta - (a x v) sin theta``. Samples are
    independent: the result does not depend on how they are split between threads."""
    for j in range(m):
        i00 = 0.0; i01 = 0.0; i02 = 0.0
        i10 = 0.0; i11 = 0.0; i12 = 0.0
        i20 = 0.0; i21 = 0.0; i22 = 0.0
        i30 = 0.0; i31 = 0.0; i32 = 0.0
        seg = seg_first[j]
        for nd in range(node_ptr[j], node_ptr[j + 1]):
            seg = nodes_seg[nd]
            wq = nodes_w[nd]
            ib = nd if moving else 0
            turning = kinds[seg] != 0
            th, dth = _angle(seg, nodes_ph[nd], nodes_t[nd], t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur,
                             prof_angle)
            c = 1.0
            s = 0.0
            if turning:
                c = math.cos(th)
                s = math.sin(th)
            a0 = axes[seg, 0]
            a1 = axes[seg, 1]
            a2 = axes[seg, 2]
            for v in range(4):
                x0 = vec[ib, v, 0]
                x1 = vec[ib, v, 1]
                x2 = vec[ib, v, 2]
                if v == 2:
                    x0 += coil_b[seg, 0]
                    x1 += coil_b[seg, 1]
                    x2 += coil_b[seg, 2]
                if turning:
                    y0, y1, y2 = _about_axis(a0, a1, a2, x0, x1, x2, c, s)
                else:
                    y0 = x0
                    y1 = x1
                    y2 = x2
                if v == 0 and turning:
                    # the gimbal's own rate, along the turn axis
                    y0 += a0 * dth
                    y1 += a1 * dth
                    y2 += a2 * dth
                # mat_sb = mat_bs0^T: column c of mat_bs0
                z0 = wq * (mat_bs0[seg, 0, 0] * y0 + mat_bs0[seg, 1, 0] * y1 + mat_bs0[seg, 2, 0] * y2)
                z1 = wq * (mat_bs0[seg, 0, 1] * y0 + mat_bs0[seg, 1, 1] * y1 + mat_bs0[seg, 2, 1] * y2)
                z2 = wq * (mat_bs0[seg, 0, 2] * y0 + mat_bs0[seg, 1, 2] * y1 + mat_bs0[seg, 2, 2] * y2)
                if v == 0:
                    i00 += z0; i01 += z1; i02 += z2
                elif v == 1:
                    i10 += z0; i11 += z1; i12 += z2
                elif v == 2:
                    i20 += z0; i21 += z1; i22 += z2
                else:
                    i30 += z0; i31 += z1; i32 += z2
        integ_out[j, 0, 0] = i00; integ_out[j, 0, 1] = i01; integ_out[j, 0, 2] = i02
        integ_out[j, 1, 0] = i10; integ_out[j, 1, 1] = i11; integ_out[j, 1, 2] = i12
        integ_out[j, 2, 0] = i20; integ_out[j, 2, 1] = i21; integ_out[j, 2, 2] = i22
        integ_out[j, 3, 0] = i30; integ_out[j, 3, 1] = i31; integ_out[j, 3, 2] = i32
        # exact attitude at the end of the interval: mat_ns = mat_nb(tb) R(a, theta(tb)) mat_bs0
        tb = (k0 + j + 1) * dt
        ph = -1
        if kinds[seg] != 0 and prof_idx[seg] >= 0:
            ph = _phase_of(tb - t0s[seg], prof_idx[seg], ph_start, ph_n, ph_t)
        th, dth = _angle(seg, ph, tb, t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur, prof_angle)
        mat_bs = scratch[j, 0]
        if kinds[seg] != 0:
            _rot_into(axes, seg, th, mat_bs0, mat_bs)
        else:
            for a in range(3):
                for cc in range(3):
                    mat_bs[a, cc] = mat_bs0[seg, a, cc]
        mat_ns = scratch[j, 1]
        for a in range(3):
            for cc in range(3):
                mat_ns[a, cc] = e_mat[j, a, 0] * mat_bs[0, cc] + e_mat[j, a, 1] * mat_bs[1, cc] + e_mat[j, a, 2] * mat_bs[2, cc]
        _quat(scratch[j], 1, q_out, j)
        lab_out[j] = seg_labels[seg] if seg == seg_first[j] else -1
        turn_out[j] = seg_turn[seg]


@numba.njit(cache=True, nogil=True, inline="always")
def _rot_into(axes, seg, ang, mat_bs0, out):
    """out = R(axes[seg], ang) @ mat_bs0[seg] (Rodrigues), without array views."""
    c = math.cos(ang)
    s = math.sin(ang)
    ax = axes[seg, 0]
    ay = axes[seg, 1]
    az = axes[seg, 2]
    k = 1.0 - c
    r00 = c + ax * ax * k; r01 = ax * ay * k - az * s; r02 = ax * az * k + ay * s
    r10 = ay * ax * k + az * s; r11 = c + ay * ay * k; r12 = ay * az * k - ax * s
    r20 = az * ax * k - ay * s; r21 = az * ay * k + ax * s; r22 = c + az * az * k
    for j in range(3):
        a0 = mat_bs0[seg, 0, j]
        a1 = mat_bs0[seg, 1, j]
        a2 = mat_bs0[seg, 2, j]
        out[0, j] = r00 * a0 + r01 * a1 + r02 * a2
        out[1, j] = r10 * a0 + r11 * a1 + r12 * a2
        out[2, j] = r20 * a0 + r21 * a1 + r22 * a2


#: samples whose white-noise draws :func:`errors_kernel` makes at a time
NOISE_BATCH = 512


@numba.njit(cache=True, nogil=True)
def _draw_normals(rng, sigma, out, n):
    """``out[:n]`` = sigma times the generator's next n standard normals, in order (0 if sigma is 0: none drawn).
    ``rng``: a Generator or its state array (:func:`rins_cal.pcg.stream`)."""
    if sigma > 0.0:
        fill(rng, True, out, n)
        for i in range(n):
            out[i] = out[i] * sigma
    else:
        for i in range(n):
            out[i] = 0.0


@numba.njit(cache=True, nogil=True)
def _gyro_errors_batch(j0, j1, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, ng, dth_out, act, coef, cov,
                       gains):
    """The gyro's deterministic errors and the thermal lag of samples j0 .. j1-1 plus the white
    noise ``ng`` (three a sample, in axis order). No calls in the loop: the matrices and the
    lag's state stay in registers (a call, such as a draw, would spill them every sample).
    ``act``: also the innovations form's deterministic recursion (``coef`` from
    :meth:`rins_cal.processes.TriadProcess.innovations`, ``cov`` carried), its gains and sqrt(S)
    into ``gains[j - j0]`` for :func:`rins_cal.processes.triad_kernel_gains`: its latency-bound
    chain runs beside this loop's arithmetic."""
    p00, p01, p11 = cov[0], cov[1], cov[2]
    ph, h0, h1, q0, q1, a0, a1, aq, rr = coef[2], coef[3], coef[4], coef[5], coef[6], coef[7], coef[8], coef[9], coef[10]
    g00 = gm[0, 0]; g01 = gm[0, 1]; g02 = gm[0, 2]
    g10 = gm[1, 0]; g11 = gm[1, 1]; g12 = gm[1, 2]
    g20 = gm[2, 0]; g21 = gm[2, 1]; g22 = gm[2, 2]
    s00 = sm_b[0, 0]; s01 = sm_b[0, 1]; s02 = sm_b[0, 2]
    s10 = sm_b[1, 0]; s11 = sm_b[1, 1]; s12 = sm_b[1, 2]
    s20 = sm_b[2, 0]; s21 = sm_b[2, 1]; s22 = sm_b[2, 2]
    h00 = gth[0, 0]; h01 = gth[0, 1]; h02 = gth[0, 2]
    h10 = gth[1, 0]; h11 = gth[1, 1]; h12 = gth[1, 2]
    h20 = gth[2, 0]; h21 = gth[2, 1]; h22 = gth[2, 2]
    bg0 = bg[0] * dt; bg1 = bg[1] * dt; bg2 = bg[2] * dt
    ts0 = tau_state[0]; ts1 = tau_state[1]; ts2 = tau_state[2]
    lag = tau_c > 0.0
    omd = 1.0 - decay
    for j in range(j0, j1):
        u0 = integ[j, 3, 0]
        u1 = integ[j, 3, 1]
        u2 = integ[j, 3, 2]
        if lag:
            u0 = u0 / dt
            u1 = u1 / dt
            u2 = u2 / dt
            t0 = u0 * dt + (ts0 - u0) * omd * tau_c
            t1 = u1 * dt + (ts1 - u1) * omd * tau_c
            t2 = u2 * dt + (ts2 - u2) * omd * tau_c
            ts0 = u0 + (ts0 - u0) * decay
            ts1 = u1 + (ts1 - u1) * decay
            ts2 = u2 + (ts2 - u2) * decay
        else:
            t0 = u0
            t1 = u1
            t2 = u2
        w0 = integ[j, 0, 0]; w1 = integ[j, 0, 1]; w2 = integ[j, 0, 2]
        b0 = integ[j, 2, 0]; b1 = integ[j, 2, 1]; b2 = integ[j, 2, 2]
        o = 3 * (j - j0)
        dth_out[j, 0] = (g00 * w0 + g01 * w1 + g02 * w2 + bg0 + s00 * b0 + s01 * b1 + s02 * b2
                         + h00 * t0 + h01 * t1 + h02 * t2 + ng[o])
        dth_out[j, 1] = (g10 * w0 + g11 * w1 + g12 * w2 + bg1 + s10 * b0 + s11 * b1 + s12 * b2
                         + h10 * t0 + h11 * t1 + h12 * t2 + ng[o + 1])
        dth_out[j, 2] = (g20 * w0 + g21 * w1 + g22 * w2 + bg2 + s20 * b0 + s21 * b1 + s22 * b2
                         + h20 * t0 + h21 * t1 + h22 * t2 + ng[o + 2])
        if act:
            p00, p01, p11, k0, k1, ss = innovation_step(p00, p01, p11, ph, h0, h1, q0, q1, a0, a1, aq, rr)
            gains[j - j0, 0], gains[j - j0, 1], gains[j - j0, 2] = k0, k1, ss
    if act:
        cov[0], cov[1], cov[2] = p00, p01, p11
    tau_state[0] = ts0
    tau_state[1] = ts1
    tau_state[2] = ts2


@numba.njit(cache=True, nogil=True)
def _accel_errors_batch(j0, j1, dt, integ, am, ba, na, dv_out, act, coef, cov, gains):
    """The accelerometer's deterministic errors of samples j0 .. j1-1 plus the white noise ``na``
    (and, ``act``, the gains: :func:`_gyro_errors_batch`)."""
    p00, p01, p11 = cov[0], cov[1], cov[2]
    ph, h0, h1, q0, q1, a0, a1, aq, rr = coef[2], coef[3], coef[4], coef[5], coef[6], coef[7], coef[8], coef[9], coef[10]
    a00 = am[0, 0]; a01 = am[0, 1]; a02 = am[0, 2]
    a10 = am[1, 0]; a11 = am[1, 1]; a12 = am[1, 2]
    a20 = am[2, 0]; a21 = am[2, 1]; a22 = am[2, 2]
    ba0 = ba[0] * dt; ba1 = ba[1] * dt; ba2 = ba[2] * dt
    for j in range(j0, j1):
        f0 = integ[j, 1, 0]; f1 = integ[j, 1, 1]; f2 = integ[j, 1, 2]
        o = 3 * (j - j0)
        dv_out[j, 0] = a00 * f0 + a01 * f1 + a02 * f2 + ba0 + na[o]
        dv_out[j, 1] = a10 * f0 + a11 * f1 + a12 * f2 + ba1 + na[o + 1]
        dv_out[j, 2] = a20 * f0 + a21 * f1 + a22 * f2 + ba2 + na[o + 2]
        if act:
            p00, p01, p11, k0, k1, ss = innovation_step(p00, p01, p11, ph, h0, h1, q0, q1, a0, a1, aq, rr)
            gains[j - j0, 0], gains[j - j0, 1], gains[j - j0, 2] = k0, k1, ss
    if act:
        cov[0], cov[1], cov[2] = p00, p01, p11


@numba.njit(cache=True, nogil=True)
def _errors_batch(j0, j1, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, am, ba, ng, na, dth_out, dv_out):
    """Both triads' deterministic errors, the thermal lag and the white noise of samples j0 .. j1-1
    (:func:`_gyro_errors_batch`, :func:`_accel_errors_batch`)."""
    none = np.zeros(11)
    _gyro_errors_batch(j0, j1, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, ng, dth_out, False, none,
                       none, np.zeros((1, 3)))
    _accel_errors_batch(j0, j1, dt, integ, am, ba, na, dv_out, False, none, none, np.zeros((1, 3)))


@numba.njit(cache=True, nogil=True)
def errors_kernel(m, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, am, ba, rng_g, sg, rng_a, sa,
                  dth_out, dv_out):
    """The deterministic errors, the thermal lag (exact for a constant mean gravity direction
    over the interval) and the white noise (three draws a sample of each generator, in axis
    order: numpy's ``standard_normal((m, 3))``) on the ideal integrals, in sample order. The
    draws are made :data:`NOISE_BATCH` samples at a time (each generator's own sequence, so
    the same numbers as drawing them sample by sample), the arithmetic by
    :func:`_errors_batch`."""
    ng = np.empty(3 * NOISE_BATCH)
    na = np.empty(3 * NOISE_BATCH)
    for j0 in range(0, m, NOISE_BATCH):
        j1 = min(m, j0 + NOISE_BATCH)
        _draw_normals(rng_g, sg, ng, 3 * (j1 - j0))
        _draw_normals(rng_a, sa, na, 3 * (j1 - j0))
        _errors_batch(j0, j1, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, am, ba, ng, na,
                      dth_out, dv_out)


@numba.njit(cache=True, nogil=True)
def _triad_batch(x, act, finish, gains, rng, coef, cov, xhat, q, dith, rem, last, rngd):
    """The triad's processes (their gains given: ``act``) and quantiser on a batch ``x``, if ``finish``."""
    if act:
        triad_kernel_gains(x, gains, rng, coef, cov, xhat, q, dith, rem, last, rngd)
    elif finish:
        triad_kernel(x, rng, coef, cov, xhat, q, dith, rem, last, rngd)


@numba.njit(cache=True, nogil=True)
def gyro_errors_kernel(m, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, rng, sg, dth_out, finish,
                       coef, cov, xhat, q, dith, rem, last, rngd):
    """The gyro's part of :func:`errors_kernel` (its deterministic errors, thermal lag and white
    noise ``sg``) and, ``finish``, its processes and quantiser
    (:func:`rins_cal.processes.triad_kernel` with ``rng`` and the arguments after it), batch by
    batch while the batch is in cache. The same numbers as errors_kernel then triad_kernel:
    each stream drawn in order, the states carried. One thread can run it while another runs
    :func:`accel_errors_kernel`: the two triads share nothing."""
    ng = np.zeros(3 * NOISE_BATCH)
    gains = np.zeros((NOISE_BATCH, 3))
    act = finish and coef[1] > 0.0
    for j0 in range(0, m, NOISE_BATCH):
        j1 = min(m, j0 + NOISE_BATCH)
        _draw_normals(rng, sg, ng, 3 * (j1 - j0))
        _gyro_errors_batch(j0, j1, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, ng, dth_out, act, coef,
                           cov, gains)
        _triad_batch(dth_out[j0:j1], act, finish, gains, rng, coef, cov, xhat, q, dith, rem, last, rngd)


@numba.njit(cache=True, nogil=True)
def accel_errors_kernel(m, dt, integ, am, ba, rng, sa, dv_out, finish, coef, cov, xhat, q, dith, rem, last, rngd):
    """The accelerometer's part of :func:`errors_kernel` and its triad (:func:`gyro_errors_kernel`)."""
    na = np.zeros(3 * NOISE_BATCH)
    gains = np.zeros((NOISE_BATCH, 3))
    act = finish and coef[1] > 0.0
    for j0 in range(0, m, NOISE_BATCH):
        j1 = min(m, j0 + NOISE_BATCH)
        _draw_normals(rng, sa, na, 3 * (j1 - j0))
        _accel_errors_batch(j0, j1, dt, integ, am, ba, na, dv_out, act, coef, cov, gains)
        _triad_batch(dv_out[j0:j1], act, finish, gains, rng, coef, cov, xhat, q, dith, rem, last, rngd)


@numba.njit(cache=True, nogil=True, inline="always")
def _sincos(x):
    """(sin x, cos x): Taylor series to x^7 / x^8 for |x| <= 0.01 (truncation below 3e-22
    relative: an arcsecond wobble), to x^17 / x^16 for |x| <= 0.8 (below 1e-19; Horner
    round-off of an ulp or two), libm beyond. The roll, pitch and yaw of a moored ship stay
    within 30 deg."""
    if abs(x) > 0.8:
        return math.sin(x), math.cos(x)
    z = x * x
    if abs(x) <= 0.01:
        return (x * (1.0 - z * (1.0 / 6.0) * (1.0 - z * (1.0 / 20.0) * (1.0 - z * (1.0 / 42.0)))),
                1.0 - z * (1.0 / 2.0) * (1.0 - z * (1.0 / 12.0) * (1.0 - z * (1.0 / 30.0) * (1.0 - z * (1.0 / 56.0)))))
    s = x * (1.0 + z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0 + z * (1.0 / 362880.0 + z * (
        -1.0 / 39916800.0 + z * (1.0 / 6227020800.0 + z * (-1.0 / 1307674368000.0
                                                         + z * (1.0 / 355687428096000.0)))))))))
    c = 1.0 + z * (-0.5 + z * (1.0 / 24.0 + z * (-1.0 / 720.0 + z * (1.0 / 40320.0 + z * (-1.0 / 3628800.0 + z * (
        1.0 / 479001600.0 + z * (-1.0 / 87178291200.0 + z * (1.0 / 20922789888000.0))))))))
    return s, c


@numba.njit(cache=True, nogil=True)
def _moored_from_channels(ch, sc, mean, hm, n, mat, w, dw, pos, vel, acc):
    """The formulas of ``MooredMotion.state``: ``mat_nb = mean Rz(-yaw) Rx(pitch) Ry(roll)``,
    ``w_nb_b = Ry^T (Rx^T e3 (-yaw') + e1 pitch') + e2 roll'`` and its derivative, the centre's
    displacement ``hm (sway, surge, heave)`` and its derivatives (``hm`` the mean heading's
    rotation), at row n, from the six channels ``ch`` (yaw, pitch, roll, sway, surge, heave)
    x (value, first and second derivative), ``sc`` the (sine, cosine) of the three angles.
    Straight-line code (no branch: numba then drops the arrays' reference counts)."""
    sy = sc[0, 0]; cy = sc[0, 1]
    sp = sc[1, 0]; cp = sc[1, 1]
    sr = sc[2, 0]; cr = sc[2, 1]
    # Rz(-yaw) = [[cy, sy, 0], [-sy, cy, 0], [0, 0, 1]]; Rx(p) = [[1, 0, 0], [0, cp, -sp], [0, sp, cp]];
    # Ry(r) = [[cr, 0, sr], [0, 1, 0], [-sr, 0, cr]]
    q00 = cr; q01 = 0.0; q02 = sr
    q10 = sp * sr; q11 = cp; q12 = -sp * cr
    q20 = -cp * sr; q21 = sp; q22 = cp * cr
    e00 = cy * q00 + sy * q10; e01 = cy * q01 + sy * q11; e02 = cy * q02 + sy * q12
    e10 = -sy * q00 + cy * q10; e11 = -sy * q01 + cy * q11; e12 = -sy * q02 + cy * q12
    e20 = q20; e21 = q21; e22 = q22
    for a in range(3):
        mat[n, a, 0] = mean[a, 0] * e00 + mean[a, 1] * e10 + mean[a, 2] * e20
        mat[n, a, 1] = mean[a, 0] * e01 + mean[a, 1] * e11 + mean[a, 2] * e21
        mat[n, a, 2] = mean[a, 0] * e02 + mean[a, 1] * e12 + mean[a, 2] * e22
    yd = ch[0, 1]; pd = ch[1, 1]; rd = ch[2, 1]
    ydd = ch[0, 2]; pdd = ch[1, 2]; rdd = ch[2, 2]
    # a = Rx^T e3 (-yd) = (0, sp, cp) (-yd); b = a + e1 pd; w = Ry^T b + e2 rd
    a1 = -yd * sp
    a2 = -yd * cp
    rb0 = cr * pd - sr * a2
    rb1 = a1
    rb2 = sr * pd + cr * a2
    w[n, 0] = rb0
    w[n, 1] = rb1 + rd
    w[n, 2] = rb2
    # ad = Rx^T e3 (-ydd) - (e1 pd) x a ; bd = ad + e1 pdd
    bd0 = pdd
    bd1 = -ydd * sp + pd * a2
    bd2 = -ydd * cp - pd * a1
    # wd = Ry^T bd - (e2 rd) x (Ry^T b) + e2 rdd ; e2 x (x, y, z) = (z, 0, -x)
    dw[n, 0] = cr * bd0 - sr * bd2 - rd * rb2
    dw[n, 1] = bd1 + rdd
    dw[n, 2] = sr * bd0 + cr * bd2 + rd * rb0
    for a in range(3):
        pos[n, a] = hm[a, 0] * ch[3, 0] + hm[a, 1] * ch[4, 0] + hm[a, 2] * ch[5, 0]
        vel[n, a] = hm[a, 0] * ch[3, 1] + hm[a, 1] * ch[4, 1] + hm[a, 2] * ch[5, 1]
        acc[n, a] = hm[a, 0] * ch[3, 2] + hm[a, 1] * ch[4, 2] + hm[a, 2] * ch[5, 2]


@numba.njit(cache=True, nogil=True)
def _wobble_from_channels(ch, sc, mat0, n, mat, w, dw):
    """The formulas of :class:`rins_cal.turntable.TurntableBase`: attitude
    ``mat0 Rx(e1) Ry(e2) Rz(e3)``, rate ``w = Rz^T (Ry^T e1' x + e2' y) + e3' z`` in b and its
    derivative, at row n, from the three channels ``ch`` (e1, e2, e3) x (value, first and
    second derivative), ``sc`` the (sine, cosine) of the angles. Straight-line code."""
    s1 = sc[0, 0]; c1 = sc[0, 1]
    s2 = sc[1, 0]; c2 = sc[1, 1]
    s3 = sc[2, 0]; c3 = sc[2, 1]
    # Rx Ry Rz
    r00 = c2 * c3; r01 = -c2 * s3; r02 = s2
    r10 = c1 * s3 + s1 * s2 * c3; r11 = c1 * c3 - s1 * s2 * s3; r12 = -s1 * c2
    r20 = s1 * s3 - c1 * s2 * c3; r21 = s1 * c3 + c1 * s2 * s3; r22 = c1 * c2
    for i in range(3):
        mat[n, i, 0] = mat0[i, 0] * r00 + mat0[i, 1] * r10 + mat0[i, 2] * r20
        mat[n, i, 1] = mat0[i, 0] * r01 + mat0[i, 1] * r11 + mat0[i, 2] * r21
        mat[n, i, 2] = mat0[i, 0] * r02 + mat0[i, 1] * r12 + mat0[i, 2] * r22
    d0 = ch[0, 1]; d1 = ch[1, 1]; d2 = ch[2, 1]
    # u1 = Ry^T x e1' (in the frame after Ry) = e1' (c2, 0, s2); v = u1 + e2' y ; w = Rz^T v + e3' z
    vx = d0 * c2
    vz = d0 * s2
    vy = d1
    px = c3 * vx + s3 * vy
    py = -s3 * vx + c3 * vy
    w[n, 0] = px
    w[n, 1] = py
    w[n, 2] = vz + d2
    # d(u1) = e1'' (c2, 0, s2) - e2' y x u1 ; y x (a, 0, c) = (c, 0, -a)
    dvx = ch[0, 2] * c2 - d1 * vz
    dvz = ch[0, 2] * s2 + d1 * vx
    dvy = ch[1, 2]
    # d(Rz^T v) = Rz^T dv - e3' z x (Rz^T v) ; z x (a, b, c) = (-b, a, 0)
    dw[n, 0] = c3 * dvx + s3 * dvy + d2 * py
    dw[n, 1] = -s3 * dvx + c3 * dvy - d2 * px
    dw[n, 2] = dvz + ch[2, 2]


#: samples per block of the phasor tables of a base of sinusoids
PHASOR_BLOCK = 256


# ---------------------------------------------------------------------------- the fused kernel

@numba.njit(cache=True, nogil=True, inline="always")
def _about_axis(a0, a1, a2, x0, x1, x2, c, s):
    """x turned about the unit axis a by the angle of cosine ``c`` and sine ``s``, the sense
    of the turn frame (Rodrigues: a (a.x) + (x - a (a.x)) c - (a x x) s)."""
    ad = a0 * x0 + a1 * x1 + a2 * x2
    return (a0 * ad + (x0 - a0 * ad) * c - (a1 * x2 - a2 * x1) * s,
            a1 * ad + (x1 - a1 * ad) * c - (a2 * x0 - a0 * x2) * s,
            a2 * ad + (x2 - a2 * ad) * c - (a0 * x1 - a1 * x0) * s)


@numba.njit(cache=True, nogil=True, inline="always")
def _in_turn_frame(v, x0, x1, x2, k0, k1, k2, turning, a0, a1, a2, c, s, dth):
    """Base-frame vector v (0 rate, 1 specific force, 2 field, 3 gravity direction) in the
    turn frame: the coil's field ``k`` added to the field, turned by R(a, -theta) (cosine
    ``c``, sine ``s``) in a turn, the gimbal's own rate ``dth`` along a added to the rate.
    Scalars only."""
    if v == 2:
        x0 += k0
        x1 += k1
        x2 += k2
    if not turning:
        return x0, x1, x2
    y0, y1, y2 = _about_axis(a0, a1, a2, x0, x1, x2, c, s)
    if v == 0:
        y0 += a0 * dth
        y1 += a1 * dth
        y2 += a2 * dth
    return y0, y1, y2


@numba.njit(cache=True, nogil=True, inline="always")
def _sincos_near(x, sr, cr, dx):
    """(sin x, cos x) from those of a reference angle ``x - dx`` (sr, cr): Taylor series of
    the small step dx to dx^9 / dx^10 (truncation below 1e-20 relative for |dx| <= 0.05),
    then the angle-sum formulas (an ulp or two of round-off); libm beyond."""
    if abs(dx) > 0.05:
        return math.sin(x), math.cos(x)
    z = dx * dx
    s = dx * (1.0 - z * (1.0 / 6.0) * (1.0 - z * (1.0 / 20.0) * (1.0 - z * (1.0 / 42.0) * (1.0 - z * (1.0 / 72.0)))))
    c = 1.0 - z * (1.0 / 2.0) * (1.0 - z * (1.0 / 12.0) * (1.0 - z * (1.0 / 30.0) * (1.0 - z * (1.0 / 56.0) * (
        1.0 - z * (1.0 / 90.0)))))
    return sr * c + cr * s, cr * c - sr * s


@numba.njit(cache=True, nogil=True)
def _channels(P, ch, q, tau, whole, end, steps, offsets, camp, comega, cstart, cdrift, t, nch):
    """Values and first two derivatives of channels 0 .. nch-1 into ``ch`` (rows: channel;
    columns: value, first, second derivative) at the time ``t`` = sample start + ``tau``, from
    the phasors ``P`` of the components at the sample start: times the tabulated
    ``offsets[q]`` (a whole-sample Gauss-Legendre node), ``steps[1]`` (the sample end) or
    ``exp(i omega tau)`` (any other node). A channel's drift adds ``cdrift[c] t``."""
    for c in range(nch):
        v0 = cdrift[c] * t
        v1 = cdrift[c]
        v2 = 0.0
        for i in range(cstart[c], cstart[c + 1]):
            pr = P[i, 0]
            pi = P[i, 1]
            if end:
                er = steps[1, i, 0]
                ei = steps[1, i, 1]
            elif whole:
                er = offsets[q, i, 0]
                ei = offsets[q, i, 1]
            else:
                ei = math.sin(comega[i] * tau)
                er = math.cos(comega[i] * tau)
            sn = pr * ei + pi * er
            aw = camp[i] * comega[i]
            v0 += camp[i] * sn
            v1 += aw * (pr * er - pi * ei)
            v2 -= aw * comega[i] * sn
        ch[c, 0] = v0
        ch[c, 1] = v1
        ch[c, 2] = v2


@numba.njit(cache=True, nogil=True, inline="always")
def _qmul(a0, a1, a2, a3, b0, b1, b2, b3):
    """The quaternion product a b (scalar first)."""
    return (a0 * b0 - a1 * b1 - a2 * b2 - a3 * b3, a0 * b1 + a1 * b0 + a2 * b3 - a3 * b2,
            a0 * b2 - a1 * b3 + a2 * b0 + a3 * b1, a0 * b3 + a1 * b2 - a2 * b1 + a3 * b0)


@numba.njit(cache=True, nogil=True)
def _node_scratch(nc):
    """Working space of a node's state (the kernels' own, one set a call): phasors of the
    ``nc`` components, channels, sines and cosines, attitude, rate and its derivative,
    displacement, velocity, acceleration, base-frame vectors, quaternion."""
    return (np.zeros((max(nc, 1), 2)), np.zeros((6, 3)), np.zeros((3, 2)), np.empty((1, 3, 3)), np.empty((1, 3)),
            np.empty((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.zeros((1, 3)), np.empty((1, 4, 3)),
            np.empty((1, 4)))


@numba.njit(cache=True, nogil=True)
def _centre_fixed(bkind, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n):
    """A base that turns about a fixed centre with the IMU on it (a turntable base without
    lever arm): the IMU stays at the site, its n-frame vectors are the site's, computed once
    by the same formulas (so the same numbers). ``(fixed, vectors (4, 3))``."""
    fixed = bkind == 2 and lever[0] == 0.0 and lever[1] == 0.0 and lever[2] == 0.0
    vn0 = np.zeros((4, 3))
    if fixed:
        z = np.zeros((1, 3))
        vb = np.empty((1, 4, 3))
        _vectors_of(np.eye(3).reshape(1, 3, 3), z, z, z, z, z, 0, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n,
                    vb, 0)
        vn0[:, :] = vb[0]
    return fixed, vn0


@numba.njit(cache=True, nogil=True)
def quadrature_kernel(k0, m, dt, t0s, durs, kinds, rates, axes, mat_bs0, q_bs0, coil_b, ph_start, ph_n, ph_t,
                      ph_c, prof_idx, prof_dur, prof_angle, seg_labels, seg_turn, bkind, vec0, q_nb0, anchors, steps,
                      offsets, camp, comega, cstart, cdrift, mean, hm, lever, lat0, sin0, cos0, h0, m0, n0c0,
                      field_n, gl_x, gl_w, integ_out, q_out, lab_out, turn_out):
    """The ideal integrals of samples k0 .. k0+m-1 in one pass, every node's base state,
    base-frame vectors and gimbal rotation computed where it is used (nothing stored per
    node): ``integ_out[j]`` = (Int w_is_s, Int f_s, Int B_s, Int u_s), ``q_out[j]`` the exact
    attitude at the sample end, its stop label and turn number.

    The base (``bkind``): 0 static (``vec0`` the base-frame vectors, ``q_nb0`` its attitude);
    1 a moored ship (:func:`_moored_from_channels`), 2 a wobbling turntable base
    (:func:`_wobble_from_channels`), both from channels of sinusoids by block phasors (the
    phasor of component i at the start of sample k is ``anchors[b, i] steps[k - b B, i]``, b
    the block of k, ``B = PHASOR_BLOCK``; at a whole-sample Gauss-Legendre node times
    ``offsets[q, i]``, at the sample end times ``steps[1, i]``, at any other node times
    ``exp(i omega tau)``; ``anchors`` row 0 the block of k0) plus a drift. The physics of a
    node is :func:`base_vectors_kernel`'s, the gimbal :func:`ideal_kernel`'s, the pieces
    :func:`nodes_kernel`'s.

    Trigonometry: the base angles' sines and cosines at the sample end by :func:`_sincos`,
    at the nodes from those by :func:`_sincos_near`; in a turn, sin and cos of the half turn
    angle at the sample end (libm) give the end attitude ``q_nb(tb) q(a, theta) q_bs0`` and,
    by the double-angle formulas, the reference of the nodes of a whole sample (a piece of a
    cut sample takes its middle node's). Each sample is computed alone: the result does not
    depend on how the samples are split between calls or threads."""
    nseg = t0s.shape[0]
    nc = camp.shape[0]
    seg = np.searchsorted(t0s, k0 * dt, side="right") - 1
    if seg < 0:
        seg = 0
    b0 = k0 // PHASOR_BLOCK
    P, ch, sc, smat, sw, sdw, spos, svel, sacc, vb, qe = _node_scratch(nc)
    sce = np.zeros((3, 2))
    vb[:] = vec0[0]
    acc = np.zeros((4, 3))
    tot = np.zeros((4, 3))
    nq = gl_x.shape[0]
    nch = 6 if bkind == 1 else 3
    centre_fixed, vn0 = _centre_fixed(bkind, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n)
    qn0 = q_nb0[0]; qn1 = q_nb0[1]; qn2 = q_nb0[2]; qn3 = q_nb0[3]
    for j in range(m):
        k = k0 + j
        ta = k * dt
        tb = (k + 1) * dt
        while seg + 1 < nseg and t0s[seg + 1] <= ta:
            seg += 1
        seg_first = seg
        ye0 = 0.0; ye1 = 0.0; ye2 = 0.0
        if bkind > 0:
            bb = k // PHASOR_BLOCK - b0
            r = k - (k // PHASOR_BLOCK) * PHASOR_BLOCK
            for i in range(nc):
                P[i, 0] = anchors[bb, i, 0] * steps[r, i, 0] - anchors[bb, i, 1] * steps[r, i, 1]
                P[i, 1] = anchors[bb, i, 0] * steps[r, i, 1] + anchors[bb, i, 1] * steps[r, i, 0]
            # the base attitude at the sample end first: its angles are the nodes' reference
            _channels_inl(P, ch, 0, dt, False, True, steps, offsets, camp, comega, cstart, cdrift, tb, 3)
            ye0 = ch[0, 0]; ye1 = ch[1, 0]; ye2 = ch[2, 0]
            for c in range(3):
                sce[c, 0], sce[c, 1] = _sincos(ch[c, 0])
            if bkind == 1:
                _moored_inl(ch, sce, mean, hm, 0, smat, sw, sdw, spos, svel, sacc)
            else:
                _wobble_inl(ch, sce, mean, 0, smat, sw, sdw)
            _quat(smat, 0, qe, 0)
            qn0 = qe[0, 0]; qn1 = qe[0, 1]; qn2 = qe[0, 2]; qn3 = qe[0, 3]
        for v in range(4):
            for c in range(3):
                tot[v, c] = 0.0
        t = ta
        ph = -1
        if kinds[seg] != 0 and prof_idx[seg] >= 0:
            ph = _phase_of(t - t0s[seg], prof_idx[seg], ph_start, ph_n, ph_t)
        sh_e = 0.0
        ch_e = 1.0
        end_done = False
        while True:
            t_hi, h, cut_phase = _piece(seg, ph, t, ta, tb, dt, t0s, durs, prof_idx, ph_start, ph_n, ph_t)
            whole = t == ta and t_hi == tb
            if h > 0.0:
                half = 0.5 * h
                mid = t + half
                turning = kinds[seg] != 0
                a0 = axes[seg, 0]
                a1 = axes[seg, 1]
                a2 = axes[seg, 2]
                for v in range(4):
                    for c in range(3):
                        acc[v, c] = 0.0
                if bkind == 0 and not turning:
                    for v in range(4):
                        for c in range(3):
                            acc[v, c] = h * vec0[0, v, c]
                    for c in range(3):
                        acc[2, c] += h * coil_b[seg, c]
                else:
                    th_r = 0.0
                    sr = 0.0
                    cr = 1.0
                    if turning:
                        if whole:
                            # the end's half angle: the end attitude and, doubled, the nodes' reference
                            th_r, _ = _angle(seg, ph, tb, t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur,
                                             prof_angle)
                            sh_e = math.sin(0.5 * th_r)
                            ch_e = math.cos(0.5 * th_r)
                            end_done = True
                            sr = 2.0 * sh_e * ch_e
                            cr = (ch_e - sh_e) * (ch_e + sh_e)
                        else:
                            th_r, _ = _angle(seg, ph, mid, t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur,
                                             prof_angle)
                            sr = math.sin(th_r)
                            cr = math.cos(th_r)
                    for qq in range(nq):
                        tq = mid + gl_x[qq] * half
                        wq = gl_w[qq] * half
                        if bkind > 0:
                            _channels_inl(P, ch, qq, tq - ta, whole, False, steps, offsets, camp, comega, cstart, cdrift,
                                      tq, nch)
                            sc[0, 0], sc[0, 1] = _sincos_near(ch[0, 0], sce[0, 0], sce[0, 1], ch[0, 0] - ye0)
                            sc[1, 0], sc[1, 1] = _sincos_near(ch[1, 0], sce[1, 0], sce[1, 1], ch[1, 0] - ye1)
                            sc[2, 0], sc[2, 1] = _sincos_near(ch[2, 0], sce[2, 0], sce[2, 1], ch[2, 0] - ye2)
                            if bkind == 1:
                                _moored_inl(ch, sc, mean, hm, 0, smat, sw, sdw, spos, svel, sacc)
                            else:
                                _wobble_inl(ch, sc, mean, 0, smat, sw, sdw)
                            if centre_fixed:
                                # no translation, no lever arm: the site's vectors turned into b
                                for a in range(3):
                                    for v in range(4):
                                        vb[0, v, a] = smat[0, 0, a] * vn0[v, 0] + smat[0, 1, a] * vn0[v, 1] \
                                            + smat[0, 2, a] * vn0[v, 2]
                                    vb[0, 0, a] += sw[0, a]
                            else:
                                _vectors_inl(smat, sw, sdw, spos, svel, sacc, 0, lever, lat0, sin0, cos0, h0, m0,
                                            n0c0, field_n, vb, 0)
                        s = 0.0
                        cth = 1.0
                        dth = 0.0
                        if turning:
                            th, dth = _angle(seg, ph, tq, t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur,
                                             prof_angle)
                            s, cth = _sincos_near(th, sr, cr, th - th_r)
                        for v in range(4):
                            y0, y1, y2 = _in_turn_frame(v, vb[0, v, 0], vb[0, v, 1], vb[0, v, 2], coil_b[seg, 0],
                                                        coil_b[seg, 1], coil_b[seg, 2], turning, a0, a1, a2, cth, s,
                                                        dth)
                            acc[v, 0] += wq * y0
                            acc[v, 1] += wq * y1
                            acc[v, 2] += wq * y2
                # mat_sb = mat_bs0^T R(a, -theta): the turn-frame integrals into s, once a piece
                for v in range(4):
                    for c in range(3):
                        tot[v, c] += mat_bs0[seg, 0, c] * acc[v, 0] + mat_bs0[seg, 1, c] * acc[v, 1] \
                            + mat_bs0[seg, 2, c] * acc[v, 2]
            if t_hi >= tb:
                break
            t = t_hi
            seg, ph, past = _next_piece(seg, ph, cut_phase, nseg, kinds, prof_idx, ph_start)
            if past:
                break
        for v in range(4):
            for c in range(3):
                integ_out[j, v, c] = tot[v, c]
        # the exact attitude at the sample end: q_ns = q_nb(tb) q(a, theta(tb)) q_bs0
        p0 = q_bs0[seg, 0]; p1 = q_bs0[seg, 1]; p2 = q_bs0[seg, 2]; p3 = q_bs0[seg, 3]
        if kinds[seg] != 0:
            if not end_done:
                phe = -1
                if prof_idx[seg] >= 0:
                    phe = _phase_of(tb - t0s[seg], prof_idx[seg], ph_start, ph_n, ph_t)
                th, _ = _angle(seg, phe, tb, t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur, prof_angle)
                sh_e = math.sin(0.5 * th)
                ch_e = math.cos(0.5 * th)
            p0, p1, p2, p3 = _qmul(ch_e, axes[seg, 0] * sh_e, axes[seg, 1] * sh_e, axes[seg, 2] * sh_e, p0, p1, p2, p3)
        w0, w1, w2, w3 = _qmul(qn0, qn1, qn2, qn3, p0, p1, p2, p3)
        if w0 < 0.0:
            w0 = -w0; w1 = -w1; w2 = -w2; w3 = -w3
        q_out[j, 0] = w0
        q_out[j, 1] = w1
        q_out[j, 2] = w2
        q_out[j, 3] = w3
        lab_out[j] = seg_labels[seg] if seg == seg_first else -1
        turn_out[j] = seg_turn[seg]


# ---------------------------------------------------------------------------- block Chebyshev

#: the relative error the block interpolant's a-priori bound must meet (below round-off)
CHEB_TOL = 2.0 ** -53


# the physics of a node, inlined into _cheb_block: a call with arrays costs numba atomic
# reference counts on each (several hundred ns a node); inlined, they are pruned
_moored_inl = numba.njit(cache=True, nogil=True, inline="always")(_moored_from_channels.py_func)
_wobble_inl = numba.njit(cache=True, nogil=True, inline="always")(_wobble_from_channels.py_func)
_vectors_inl = numba.njit(cache=True, nogil=True, inline="always")(_vectors_of.py_func)
_channels_inl = numba.njit(cache=True, nogil=True, inline="always")(_channels.py_func)


@numba.njit(cache=True, nogil=True)
def _cheb_block(kb, ab0, anchors, steps, cheb_off, cheb_tau, bkind, camp, comega, cstart, cdrift, mean, hm,
                lever, lat0, sin0, cos0, h0, m0, n0c0, field_n, dt, centre_fixed, vn0, P, ch, sc, smat, sw, sdw,
                spos, svel, sacc, vb, qe, X):
    """The exact base physics at the block's Chebyshev nodes: ``X[k]`` = (w_ib_b, f_b, B_b,
    u_b, q_nb) at ``kb dt + cheb_tau[k]``, the channels from the phasors at sample kb (the
    block's first) times ``cheb_off[k]`` (``exp(i omega cheb_tau[k])``), the state and vectors
    by the one-pass kernel's formulas (:func:`_moored_from_channels` or
    :func:`_wobble_from_channels`, :func:`_vectors_of`), the quaternion of ``mat_nb`` with its
    sign kept continuous along the block."""
    nc = camp.shape[0]
    nch = 6 if bkind == 1 else 3
    bb = kb // PHASOR_BLOCK - ab0
    r = kb - (kb // PHASOR_BLOCK) * PHASOR_BLOCK
    for i in range(nc):
        P[i, 0] = anchors[bb, i, 0] * steps[r, i, 0] - anchors[bb, i, 1] * steps[r, i, 1]
        P[i, 1] = anchors[bb, i, 0] * steps[r, i, 1] + anchors[bb, i, 1] * steps[r, i, 0]
    t_b = kb * dt
    for k in range(cheb_tau.shape[0]):
        t = t_b + cheb_tau[k]
        # the channels at the node: the block's phasors times the node's offsets
        _channels_inl(P, ch, k, 0.0, True, False, steps, cheb_off, camp, comega, cstart, cdrift, t, nch)
        for c in range(3):
            sc[c, 0], sc[c, 1] = _sincos(ch[c, 0])
        if bkind == 1:
            _moored_inl(ch, sc, mean, hm, 0, smat, sw, sdw, spos, svel, sacc)
        else:
            _wobble_inl(ch, sc, mean, 0, smat, sw, sdw)
        if centre_fixed:
            for a in range(3):
                for v in range(4):
                    vb[0, v, a] = smat[0, 0, a] * vn0[v, 0] + smat[0, 1, a] * vn0[v, 1] + smat[0, 2, a] * vn0[v, 2]
                vb[0, 0, a] += sw[0, a]
        else:
            _vectors_inl(smat, sw, sdw, spos, svel, sacc, 0, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n, vb, 0)
        for v in range(4):
            for a in range(3):
                X[k, 3 * v + a] = vb[0, v, a]
        _quat(smat, 0, qe, 0)
        sg = 1.0
        if k > 0 and (qe[0, 0] * X[k - 1, 12] + qe[0, 1] * X[k - 1, 13] + qe[0, 2] * X[k - 1, 14]
                      + qe[0, 3] * X[k - 1, 15]) < 0.0:
            sg = -1.0
        for a in range(4):
            X[k, 12 + a] = sg * qe[0, a]


@numba.njit(cache=True, nogil=True)
def _to_s_frame(t_b, seg, ph, cheb_tau, t0s, kinds, rates, axes, mat_bs0, q_bs0, coil_b, ph_t, ph_c, prof_idx,
                prof_dur, prof_angle, X):
    """The block's node values in b (:func:`_cheb_block`) turned into the integrand in s and the
    attitude ``q_ns``, in place, for the samples of the block inside the stop or constant-rate
    turn ``seg`` (``ph`` -1), or inside phase ``ph`` of its ramped turn (the phase's cubic
    ``theta(t)`` continued over the whole block, also beyond the phase and the profile's end:
    the interpolated function must be analytic; only the samples inside the phase use it):
    ``w_is_s = mat_s0b R(a, -theta) w_ib_b + mat_s0b a theta'``, ``f_s``, ``B_s`` (the coil's
    field added in b), ``u_s`` likewise, ``q_ns = q_nb q(a, theta) q_bs0`` (sign continuous)."""
    a0 = axes[seg, 0]
    a1 = axes[seg, 1]
    a2 = axes[seg, 2]
    turning = kinds[seg] != 0
    ramped = turning and ph >= 0
    q = max(ph, 0)
    tq = ph_t[q]
    c0 = ph_c[q, 0]; c1 = ph_c[q, 1]; c2 = ph_c[q, 2]; c3 = ph_c[q, 3]
    ts = t0s[seg]
    p0 = q_bs0[seg, 0]; p1 = q_bs0[seg, 1]; p2 = q_bs0[seg, 2]; p3 = q_bs0[seg, 3]
    for k in range(cheb_tau.shape[0]):
        if ramped:
            # _turn_angle's formulas without its clamp at the profile's end
            x = (t_b + cheb_tau[k] - ts) - tq
            th = c0 + x * (c1 + x * (c2 + x * c3))
            dth = c1 + x * (2.0 * c2 + 3.0 * x * c3)
        else:
            th, dth = _angle(seg, -1, t_b + cheb_tau[k], t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur,
                             prof_angle)
        c = 1.0
        s = 0.0
        g0 = p0; g1 = p1; g2 = p2; g3 = p3
        if turning:
            c = math.cos(th)
            s = math.sin(th)
            sh = math.sin(0.5 * th)
            chh = math.cos(0.5 * th)
            g0, g1, g2, g3 = _qmul(chh, a0 * sh, a1 * sh, a2 * sh, p0, p1, p2, p3)
        for v in range(4):
            y0, y1, y2 = _in_turn_frame(v, X[k, 3 * v], X[k, 3 * v + 1], X[k, 3 * v + 2], coil_b[seg, 0],
                                        coil_b[seg, 1], coil_b[seg, 2], turning, a0, a1, a2, c, s, dth)
            for cc in range(3):
                X[k, 3 * v + cc] = mat_bs0[seg, 0, cc] * y0 + mat_bs0[seg, 1, cc] * y1 + mat_bs0[seg, 2, cc] * y2
        w0, w1, w2, w3 = _qmul(X[k, 12], X[k, 13], X[k, 14], X[k, 15], g0, g1, g2, g3)
        if k > 0 and w0 * X[k - 1, 12] + w1 * X[k - 1, 13] + w2 * X[k - 1, 14] + w3 * X[k - 1, 15] < 0.0:
            w0 = -w0; w1 = -w1; w2 = -w2; w3 = -w3
        X[k, 12] = w0
        X[k, 13] = w1
        X[k, 14] = w2
        X[k, 15] = w3


@numba.njit(cache=True, nogil=True)
def _fold(Xs, XEI, XOI, XEQ, XOQ):
    """The node values ``Xs`` (N, 16) folded about the block's centre (the Chebyshev points are
    symmetric: node N-1-k is node k reflected): the even parts ``(x_k + x_{N-1-k}) / 2`` (and the
    middle node of an odd N) and the odd parts ``(x_k - x_{N-1-k}) / 2``, transposed (a column a
    node), the integrand's 12 columns and the quaternion's 4 apart."""
    nn = Xs.shape[0]
    h = nn // 2
    for k in range(h):
        for c in range(12):
            a = Xs[k, c]
            b = Xs[nn - 1 - k, c]
            XEI[c, k] = 0.5 * (a + b)
            XOI[c, k] = 0.5 * (a - b)
        for c in range(4):
            a = Xs[k, 12 + c]
            b = Xs[nn - 1 - k, 12 + c]
            XEQ[c, k] = 0.5 * (a + b)
            XOQ[c, k] = 0.5 * (a - b)
    if nn % 2 == 1:
        for c in range(12):
            XEI[c, h] = Xs[h, c]
        for c in range(4):
            XEQ[c, h] = Xs[h, 12 + c]


@numba.njit(cache=True, nogil=True)
def probe_kernel(kbs, segs, phs, anchors, dt, t0s, kinds, rates, axes, mat_bs0, q_bs0, coil_b, ph_t, ph_c,
                 prof_idx, prof_dur, prof_angle, bkind, steps, cheb_off, cheb_tau, camp, comega, cstart, cdrift,
                 mean, hm, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n, out):
    """The values :func:`cheb_kernel` interpolates, at the Chebyshev points ``cheb_tau`` of the
    blocks starting at samples ``kbs``: for probe i the block's node values in b
    (:func:`_cheb_block`, ``anchors[i]`` the phasors of its phasor block) turned into the
    integrand in s of segment ``segs[i]`` (phase ``phs[i]``, -1 for a stop or a constant-rate
    turn; :func:`_to_s_frame`), into ``out[i]`` ``(N, 16)``: the same functions as the kernel
    interpolates, for the degree's a-posteriori check (:func:`probe_degree`)."""
    nc = camp.shape[0]
    P, ch, sc, smat, sw, sdw, spos, svel, sacc, vb, qe = _node_scratch(nc)
    centre_fixed, vn0 = _centre_fixed(bkind, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n)
    X = np.zeros((cheb_tau.shape[0], 16))
    for i in range(kbs.shape[0]):
        kb = kbs[i]
        _cheb_block(kb, kb // PHASOR_BLOCK, anchors[i:i + 1], steps, cheb_off, cheb_tau, bkind, camp, comega,
                    cstart, cdrift, mean, hm, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n, dt, centre_fixed, vn0,
                    P, ch, sc, smat, sw, sdw, spos, svel, sacc, vb, qe, X)
        _to_s_frame(kb * dt, segs[i], phs[i], cheb_tau, t0s, kinds, rates, axes, mat_bs0, q_bs0, coil_b, ph_t,
                    ph_c, prof_idx, prof_dur, prof_angle, X)
        for k in range(X.shape[0]):
            for c in range(16):
                out[i, k, c] = X[k, c]


@numba.njit(cache=True, nogil=True)
def cheb_kernel(k0, m, dt, t0s, durs, kinds, rates, axes, mat_bs0, q_bs0, coil_b, ph_start, ph_n, ph_t,
                ph_c, prof_idx, prof_dur, prof_angle, seg_labels, seg_turn, bkind, S, ab0, anchors, steps, cheb_off,
                cheb_tau, u_int, d_int, u_end, d_end, camp, comega, cstart, cdrift, mean, hm, lever, lat0, sin0,
                cos0, h0, m0, n0c0, field_n, integ_out, q_out, lab_out, turn_out, direct, ramps):
    """:func:`quadrature_kernel`'s results for a moored ship (``bkind`` 1) or a turntable base
    (2) from a block Chebyshev interpolant of the integrand in s and the attitude.

    Block b holds the samples ``b S .. b S + S - 1`` (aligned to the run, not to the chunk);
    the exact physics is evaluated at its N Chebyshev points (:func:`_cheb_block`), the gimbal
    of a stop or constant-rate turn applied there (:func:`_to_s_frame`, ``X`` (N, 16)); a
    whole sample inside that segment takes the integral of the interpolant over the sample
    and its attitude at the sample end (normalised). Both are linear maps of the node values
    whose rows come in mirror pairs (sample r and sample S-1-r, the end points p dt and
    (S - p) dt): with the node values folded into even and odd parts about the block's centre
    (:func:`_fold`), a pair is ``P +- Q``, ``P = U @ even``, ``Q = D @ odd`` (``u_int``,
    ``d_int``, ``u_end``, ``d_end``: the rows of the first of each pair, transposed; half the
    multiplications of the plain products), four BLAS products of the same shapes every
    block (``even^T @ U^T``: the long side the rows, the faster shape for BLAS). With
    ``ramps`` True the whole samples inside one phase of a ramped turn take the interpolant
    of the phase's own gimbal polynomial (:func:`_to_s_frame`; the plan's bound covers it,
    :func:`chebyshev_bound`), except the sample that ends the profile (its end attitude is
    the commanded angle exactly, the direct kernel's). The samples a segment or phase
    boundary cuts (and, without ``ramps``, those of a ramped turn) are left to
    :func:`quadrature_kernel` (``direct[j]`` True; ``anchors`` and ``steps`` are its block
    phasors, row 0 the block of sample ``ab0 PHASOR_BLOCK``). The block and the degree are
    chosen so that the interpolant is exact to below round-off (:func:`chebyshev_plan`).
    Each sample depends only on its block: the result does not depend on chunks or threads.
    The samples of a block and segment are written in one run (no division a sample)."""
    nseg = t0s.shape[0]
    nc = camp.shape[0]
    nn = cheb_tau.shape[0]
    h = nn // 2
    ne = nn - h
    seg = np.searchsorted(t0s, k0 * dt, side="right") - 1
    if seg < 0:
        seg = 0
    P, ch, sc, smat, sw, sdw, spos, svel, sacc, vb, qe = _node_scratch(nc)
    X = np.zeros((nn, 16))
    Xs = np.zeros((nn, 16))
    XEI = np.zeros((12, ne))
    XOI = np.zeros((12, d_int.shape[0]))
    XEQ = np.zeros((4, ne))
    XOQ = np.zeros((4, d_int.shape[0]))
    PI = np.zeros((12, u_int.shape[1]))
    QI = np.zeros((12, u_int.shape[1]))
    PE = np.zeros((4, u_end.shape[1]))
    QE = np.zeros((4, u_end.shape[1]))
    centre_fixed, vn0 = _centre_fixed(bkind, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n)
    cur = -1
    sseg = -1
    sph = -1
    j = 0
    while j < m:
        k = k0 + j
        while seg + 1 < nseg and t0s[seg + 1] <= k * dt:
            seg += 1
        ph = -1
        e_lim = 1e300
        e_strict = False
        if not _smooth_sample(k, dt, seg, nseg, t0s, durs, kinds, prof_idx):
            ph, e_lim, e_strict = _ramp_phase(k, dt, seg, nseg, t0s, durs, kinds, prof_idx, ph_start, ph_n, ph_t,
                                              prof_dur, ramps)
            if ph < 0:
                # cut by a boundary (or a ramped turn without ramps): left to the direct kernel
                direct[j] = True
                j += 1
                continue
        blk = k // S
        if blk != cur:
            cur = blk
            sseg = -1
            _cheb_block(blk * S, ab0, anchors, steps, cheb_off, cheb_tau, bkind, camp, comega, cstart, cdrift,
                        mean, hm, lever, lat0, sin0, cos0, h0, m0, n0c0, field_n, dt, centre_fixed, vn0, P, ch, sc,
                        smat, sw, sdw, spos, svel, sacc, vb, qe, X)
        if sseg != seg or sph != ph:
            # the integrand in s of this segment (or phase) over the block (a turn's angle rate x t,
            # or the phase's cubic, continued beyond it), the block's integrals and end attitudes at
            # once (BLAS: the same shapes every block and segment, so the same bits for any chunking)
            sseg = seg
            sph = ph
            for kk in range(nn):
                for c in range(16):
                    Xs[kk, c] = X[kk, c]
            _to_s_frame(blk * S * dt, seg, ph, cheb_tau, t0s, kinds, rates, axes, mat_bs0, q_bs0, coil_b, ph_t,
                        ph_c, prof_idx, prof_dur, prof_angle, Xs)
            _fold(Xs, XEI, XOI, XEQ, XOQ)
            np.dot(XEI, u_int, PI)
            np.dot(XEQ, u_end, PE)
            if h > 0:
                np.dot(XOI, d_int, QI)
                np.dot(XOQ, d_end, QE)
        # the run of samples of this block and segment: whole samples inside it, in this chunk
        r0 = k - blk * S
        r1 = min(S, r0 + m - j)
        s_end = t0s[seg] + durs[seg]
        t_next = t0s[seg + 1] if seg + 1 < nseg else 1e300
        lab_s = seg_labels[seg]
        turn_s = seg_turn[seg]
        last = seg + 1 >= nseg
        r = r0
        while r < r1:
            kk = blk * S + r
            if r > r0 and not (kk * dt < t_next and (last or (kk + 1) * dt <= s_end)):
                break
            if r > r0 and ph >= 0 and ((kk + 1) * dt > e_lim or (e_strict and (kk + 1) * dt >= e_lim)):
                break
            i = r
            sg = 1.0
            if 2 * r > S - 1:
                i = S - 1 - r
                sg = -1.0
            jj = j + r - r0
            for v in range(4):
                integ_out[jj, v, 0] = PI[3 * v, i] + sg * QI[3 * v, i]
                integ_out[jj, v, 1] = PI[3 * v + 1, i] + sg * QI[3 * v + 1, i]
                integ_out[jj, v, 2] = PI[3 * v + 2, i] + sg * QI[3 * v + 2, i]
            p = r + 1
            ie = p
            se = 1.0
            if 2 * p > S:
                ie = S - p
                se = -1.0
            w0 = PE[0, ie] + se * QE[0, ie]
            w1 = PE[1, ie] + se * QE[1, ie]
            w2 = PE[2, ie] + se * QE[2, ie]
            w3 = PE[3, ie] + se * QE[3, ie]
            f = 1.0 / math.sqrt(w0 * w0 + w1 * w1 + w2 * w2 + w3 * w3)
            if w0 < 0.0:
                f = -f
            q_out[jj, 0] = w0 * f
            q_out[jj, 1] = w1 * f
            q_out[jj, 2] = w2 * f
            q_out[jj, 3] = w3 * f
            lab_out[jj] = lab_s
            turn_out[jj] = turn_s
            direct[jj] = False
            r += 1
        j += r - r0


@numba.njit(cache=True, nogil=True, inline="always")
def _smooth_sample(k, dt, seg, nseg, t0s, durs, kinds, prof_idx):
    """Whether sample k (in segment ``seg``) lies whole inside a stop or a constant-rate turn."""
    return (kinds[seg] == 0 or prof_idx[seg] < 0) and (seg + 1 >= nseg or (k + 1) * dt <= t0s[seg] + durs[seg])


@numba.njit(cache=True, nogil=True, inline="always")
def _ramp_phase(k, dt, seg, nseg, t0s, durs, kinds, prof_idx, ph_start, ph_n, ph_t, prof_dur, ramps):
    """For sample k of a ramped turn ``seg``: ``(ph, lim, strict)``, the phase the whole sample
    lies in and the end time of the samples that do (``<= lim``, or ``< lim`` with ``strict``:
    the profile's last phase, whose final sample is the direct kernel's), or ph -1 (cut by a
    segment or phase boundary, or ends the profile, or ``ramps`` False)."""
    p = prof_idx[seg]
    ts = t0s[seg]
    s_end = ts + durs[seg]
    ta = k * dt
    tb = (k + 1) * dt
    ph = -1
    lim = 0.0
    strict = False
    if ramps and kinds[seg] != 0 and p >= 0 and (seg + 1 >= nseg or tb <= s_end):
        i = _phase_of(ta - ts, p, ph_start, ph_n, ph_t)
        last = ph_start[p] + ph_n[p] - 1
        lim = ts + ph_t[min(i + 1, ph_t.shape[0] - 1)]
        if i == last:
            lim = ts + prof_dur[p]
            strict = True
        if ta - ts >= ph_t[i] and (tb < lim or (tb == lim and not strict)):
            ph = i
    return ph, lim, strict


# ---------------------------------------------------------------------------- the driver

def _halves(gpool, calls):
    """Run ``calls`` (tuples: kernel, arguments...): the last on this thread, the others on
    ``gpool`` (None: all here, in order). The kernels release the GIL."""
    if gpool is None or len(calls) < 2:
        for fn, *a in calls:
            fn(*a)
        return
    futs = [gpool.submit(fn, *a) for fn, *a in calls[:-1]]
    fn, *a = calls[-1]
    fn(*a)
    for f in futs:
        f.result()


def _channel_tables(base):
    """A base of sinusoids as channels for :func:`quadrature_kernel`: ``(bkind, amp, omega,
    phase, start, drift, mean, hm)``, the components (zero amplitudes left out: they add
    exactly nothing) ordered by channel, channel c's being ``start[c] .. start[c + 1]``. A
    moored ship (bkind 1): yaw, pitch, roll, sway, surge, heave, its mean attitude and mean
    heading's rotation; a turntable base (bkind 2): its three tilt angles with their drifts.
    None for any other base motion."""
    from .moored import MooredMotion
    from .turntable import TurntableBase

    if isinstance(base, MooredMotion):
        waves = [base.channels[c] for c in ("yaw", "pitch", "roll", "sway", "surge", "heave")]
        comps = [(c, a, w, p) for c, wv in enumerate(waves) for a, w, p in zip(wv.amp, wv.omega, wv.phase)]
        bkind, drift, mean, hm = 1, np.zeros(6), base.mean, base._heading_mat()
    elif isinstance(base, TurntableBase):
        comps = [(c, base.amp[c, q], 2 * math.pi * base.freq[c, q], base.phase[c, q])
                 for c in range(3) for q in range(base.amp.shape[1])]
        bkind, drift, mean, hm = 2, np.concatenate([base.drift, np.zeros(3)]), base.mat_nb0, np.eye(3)
    else:
        return None
    comps = [x for x in comps if x[1] != 0.0]
    count = np.bincount(np.array([x[0] for x in comps], dtype=np.int64), minlength=6)
    start = np.concatenate([[0], np.cumsum(count)]).astype(np.int64)
    amp, omega, phase = (np.array([x[i] for x in comps], dtype=float) for i in (1, 2, 3))
    c = np.ascontiguousarray
    return bkind, amp, omega, phase, start, drift, c(mean, dtype=float), c(hm, dtype=float)


def chebyshev_bound(amp, omega, start, drift, half, n, rho, gimbal_rate=0.0, ramps=None):
    """A-priori bound on the relative error of the degree-n Chebyshev interpolant of the
    base-frame vectors and base quaternion over a block of half-length ``half`` (s) for the
    Bernstein ellipse parameter ``rho`` (Trefethen, ATAP Thm 8.2: ``4 M rho^-n / (rho - 1)``
    for f analytic in the ellipse with ``|f| <= M`` there). On the ellipse
    ``|Im t| <= y = half (rho - 1/rho) / 2``; a sinusoid ``A sin(w t + p)`` grows by at most
    ``cosh(w y)``, its imaginary part is at most ``A sinh(w y)``, so the sine and cosine of an
    angle channel grow by at most ``cosh(Theta_c)``, ``Theta_c = sum A sinh(w y) + |drift| y``
    (half angles for the quaternion: less). Every component of the vectors is a sum of at
    most a few terms each the product of at most three attitude factors (sine or cosine of
    each angle: ``prod_c cosh(Theta_c)``, counted three times over for the rate, lever-arm and
    Coriolis products) and at most two rates or one acceleration of a channel (each within
    ``cosh(w_max y)`` of its size on the real line), times smooth functions of latitude and
    height: ``M <= 16 (prod_c cosh Theta_c)^3 cosh(w_max y)^3`` relative to the vector's size.

    The gimbal turns the vectors by its angle theta: a fourth angle, ``Theta_g = |rate| y`` at a
    constant rate. ``ramps`` (rows ``c1, c2, c3, d``: a phase of a ramped turn,
    ``theta = c0 + c1 x + c2 x^2 + c3 x^3`` for x from its start, d its length) adds the cubic
    continued over any block holding a whole sample of the phase: on the ellipse
    ``Im theta(x + i v) = theta'(x) v - c3 v^3`` exactly (a cubic), with ``|v| <= y`` and x in
    ``[-e, d + e]``, ``e = half (1 + (rho + 1/rho) / 2)`` (the block starts within a block
    length before the phase and before its end; the ellipse reaches ``half (rho + 1/rho) / 2``
    from the block's centre), so ``Theta_g <= W y + |c3| y^3``, W the maximum of the quadratic
    ``|theta'|`` on that interval (at its ends or its vertex ``-c2 / (3 c3)``). The gimbal's
    own rate ``a theta'`` enters the integrand only added (``R(a, -theta) a = a``): a polynomial
    of degree <= 2, interpolated exactly by any n >= 2, so it adds nothing to the bound."""
    rho = np.asarray(rho, dtype=float)
    y = half * (rho - 1.0 / rho) / 2.0
    with np.errstate(over="ignore"):
        theta = [np.sum(amp[start[c]:start[c + 1], None] * np.sinh(np.multiply.outer(omega[start[c]:start[c + 1]], y)),
                        axis=0) + abs(float(drift[c])) * y for c in range(3)]
    th_g = abs(gimbal_rate) * y
    if ramps is not None and len(ramps):
        r = np.asarray(ramps, dtype=float)
        c1, c2, c3 = r[:, 0:1], r[:, 1:2], r[:, 2:3]
        e = half * (1.0 + 0.5 * (rho + 1.0 / rho))[None, :]
        lo, hi = -e, r[:, 3:4] + e

        def rate(x):
            return np.abs(c1 + x * (2.0 * c2 + 3.0 * c3 * x))

        w = np.maximum(rate(lo), rate(hi))
        with np.errstate(divide="ignore", invalid="ignore"):
            xv = np.where(c3 != 0.0, -c2 / (3.0 * np.where(c3 != 0.0, c3, 1.0)), 0.0)
        w = np.where((xv > lo) & (xv < hi), np.maximum(w, rate(xv)), w)
        th_r = w * y[None, :] + np.abs(c3) * y[None, :] ** 3
        th_g = np.maximum(th_g, np.max(th_r, axis=0))
    theta.append(th_g)
    w_max = max(float(np.max(omega)) if omega.size else 0.0, abs(gimbal_rate))
    log_m = math.log(8.0) + 2.0 * sum(_log_cosh(x) for x in theta) + 2.0 * _log_cosh(w_max * y)
    return np.exp(np.minimum(math.log(4.0) + log_m - n * np.log(rho) - np.log(rho - 1.0), 700.0))


def _log_cosh(x):
    x = np.abs(x)
    return x + np.log1p(np.exp(-2.0 * x)) - math.log(2.0)


#: the cost model of :func:`chebyshev_plan`, ns on the reference machine (bench_kinematics):
#: one exact node (plus per component), one node of a sample's products (BLAS), and the
#: sample a segment boundary cuts (the node path)
_NODE_NS = (500.0, 5.0)
_DOT_NS = 3.0
_CUT_NS = 1500.0


def chebyshev_plan(amp, omega, start, drift, dt, gimbal_rate=0.0, seg_samples=np.inf, max_nodes=40, ramps=None,
                   degree=None):
    """The block (samples ``S``) and node count (``N``) of the block Chebyshev interpolant for
    a base of sinusoids, ``(S, N, bound)``, or None when no block length meets
    :data:`CHEB_TOL` with at most ``max_nodes`` nodes cheaper than evaluating the physics at
    every quadrature node. Among block lengths of 0.25 to 8 s, the cheapest by a cost model
    (exact nodes a sample ``N / S``, the per-sample products ``N``, at each segment boundary
    a cut sample and a block's products more) whose bound (:func:`chebyshev_bound`,
    minimised over the ellipse) is below the tolerance; ``ramps`` the phases of ramped turns
    the interpolant is to cover (:func:`chebyshev_bound`). ``degree(S, N)``, where given,
    lowers the a-priori N of each block length to what the run's own functions need
    (``(N', estimate)``, :func:`probe_degree`); the plan's third entry is then the estimate
    where N' < N."""
    node = _NODE_NS[0] + _NODE_NS[1] * omega.size
    best = None
    rhos = np.geomspace(1.5, 200.0, 60)
    # with the a-posteriori check, a-priori counts up to PROBE_MAX_NODES are probed (the bound is
    # pessimistic by several nodes, the more the longer the block); the plan's count stays <= max_nodes
    ns = np.arange(4, max_nodes if degree is None else max(max_nodes, PROBE_MAX_NODES))
    for secs in (0.25, 0.5, 1.0, 2.0, 4.0, 8.0):
        S = int(round(secs / dt))
        if S < 1:
            continue
        # the bound for every degree n and ellipse rho at once (chebyshev_bound is linear in n in logs)
        b1 = chebyshev_bound(amp, omega, start, drift, 0.5 * S * dt, 0, rhos, gimbal_rate, ramps)
        with np.errstate(divide="ignore", over="ignore"):
            b = np.min(np.log(b1)[None, :] - ns[:, None] * np.log(rhos)[None, :], axis=1)
        ok = np.flatnonzero(b <= math.log(CHEB_TOL))
        if ok.size:
            N = int(ns[ok[0]]) + 1
            err = float(np.exp(b[ok[0]]))
            if degree is not None:
                n_p, e_p = degree(S, N)
                if n_p < N:
                    N, err = n_p, e_p
            if N > max_nodes:
                continue
            cost = node * N / S + _DOT_NS * N + (_CUT_NS + _DOT_NS * N * S) / seg_samples
            if best is None or cost < best[0]:
                best = (cost, S, N, err)
    if best is None or best[0] >= 4.0 * node:
        return None
    return best[1], best[2], best[3]


def _lagrange_rows(tau, nodes, bary):
    """Rows of the Lagrange basis of ``nodes`` at the points ``tau`` (barycentric, 2nd kind)."""
    d = tau[:, None] - nodes[None, :]
    hit = d == 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        r = bary[None, :] / d
        r = r / r.sum(axis=1, keepdims=True)
    rows = np.where(hit.any(axis=1, keepdims=True), hit.astype(float), r)
    return np.ascontiguousarray(rows)


def _folded(w):
    """Rows ``w`` (R, N) of a linear map of node values as ``(U, D)`` for the even and odd parts
    of the values about the block's centre (:func:`_fold`): ``U[:, k] = w_k + w_{N-1-k}``
    (k < N/2, and the middle node's ``w`` for an odd N), ``D[:, k] = w_k - w_{N-1-k}``; the row
    itself is ``U @ even + D @ odd``, its mirror row (weights reversed) ``U @ even - D @ odd``."""
    n = w.shape[1]
    h = n // 2
    u = w[:, :h] + w[:, ::-1][:, :h]
    if n % 2:
        u = np.concatenate([u, w[:, h:h + 1]], axis=1)
    d = w[:, :h] - w[:, ::-1][:, :h]
    if h == 0:
        d = np.zeros((w.shape[0], 1))
    return np.ascontiguousarray(u), np.ascontiguousarray(d)


@functools.lru_cache(maxsize=None)
def _legendre_rule(n):
    """Gauss-Legendre nodes and weights of n points (numpy's, once a process)."""
    return np.polynomial.legendre.leggauss(n)


class _ChebTables:
    """The tables of :func:`cheb_kernel` for a block of ``S`` samples and ``N`` Chebyshev points
    of the second kind (``tau_k = S dt sin^2(pi k / (2 (N - 1)))`` from the block start): the
    integral of each Lagrange basis polynomial over each sample of the block (Gauss-Legendre
    of N/2 + 1 points: exact for their degree; the basis by the barycentric formula), its
    value at each sample end, and the components' phasor offsets ``exp(i omega tau_k)``."""

    def __init__(self, S, N, dt, omega):
        k = np.arange(N)
        self.S, self.N = S, N
        self.tau, self.off = _cheb_points(S, N, dt, omega)
        bary = (-1.0) ** k
        bary[0] *= 0.5
        bary[-1] *= 0.5
        r = np.arange(S)
        xg, wg = _legendre_rule(N // 2 + 1)
        tg = ((r[:, None] + 0.5) + 0.5 * xg[None, :]) * dt
        lg = _lagrange_rows(tg.ravel(), self.tau, bary).reshape(S, len(xg), N)
        self.w_int = np.ascontiguousarray(np.einsum("g,rgk->rk", 0.5 * dt * wg, lg))
        self.w_end = _lagrange_rows((r + 1.0) * dt, self.tau, bary)
        # the mirror-pair form (cheb_kernel): sample r and S-1-r, end points p dt and (S-p) dt
        # (p = 0 .. S: the rows of p <= S/2), rows of the first of each pair folded over the nodes
        # (transposed: a row a node, for the products node values^T @ weights^T)
        self.u_int, self.d_int = (np.ascontiguousarray(x.T) for x in _folded(self.w_int[:(S + 1) // 2]))
        self.u_end, self.d_end = (np.ascontiguousarray(x.T) for x in
                                  _folded(_lagrange_rows(np.arange(S // 2 + 1) * dt, self.tau, bary)))


def _cheb_points(S, N, dt, omega):
    """The N Chebyshev points of the second kind of a block of S samples, from its start
    (``tau_k = S dt sin^2(pi k / (2 (N - 1)))``, the last exactly ``S dt``), and the phasor
    offsets ``exp(i omega tau_k)`` of the components ``(N, n_components, 2)``."""
    k = np.arange(N)
    tau = np.ascontiguousarray(S * dt * np.sin(0.5 * np.pi * k / (N - 1)) ** 2)
    tau[-1] = S * dt
    ph = np.multiply.outer(tau, omega)
    return tau, np.ascontiguousarray(np.stack([np.cos(ph), np.sin(ph)], -1))


#: the a-posteriori degree check (:func:`probe_degree`): coefficients relative to the vector's
#: size are read down to PROBE_FLOOR (128 ulp; higher where the values' rounding is), their
#: decay down to it measured from PROBE_FROM / PROBE_FLOOR (2^10) times higher and continued
#: to CHEB_TOL; PROBE_PER_KIND pieces of each kind of segment or ramp phase, spread over the
#: run's first PROBE_SPAN seconds; a-priori counts up to PROBE_MAX_NODES probed
PROBE_FLOOR = 2.0 ** -45
PROBE_FROM = 2.0 ** -35
PROBE_PER_KIND = 6
PROBE_MAX_NODES = 64
PROBE_SPAN = 7200.0
#: a floor above this is not the values' rounding (1e-11 of a turn's integrand 100 h into a
#: run): the probe is not trusted and the a-priori count stays
PROBE_NOISE_MAX = 2.0 ** -30


def probe_degree(values, n_prior):
    """The node count the probed functions need, ``(N, estimate)``: ``values`` ``(P, n_prior,
    16)`` the integrand in s and the attitude (:func:`probe_kernel`) at the ``n_prior``
    Chebyshev points of P probe blocks, where the a-priori bound (:func:`chebyshev_bound`)
    holds, so that their Chebyshev coefficients are the functions' own (to below 2^-53).
    For each probe and vector (w, f, B, u: relative to the largest norm on the block; the
    quaternion: to 1) the coefficients' largest magnitude from degree j on, ``E_j`` (the
    envelope over probes and vectors); ``j_f`` the first degree with ``E_j <= F`` (the floor
    below), ``r`` the decay per degree from the last degree above 2^10 F to ``j_f`` (the
    coefficients of these entire functions decay faster than geometrically: the rate read
    over the visible decay is the slowest ahead); the interpolant of N points is off by at most
    ``2 sum_{j >= N} |a_j| <= 2 F r^-(N - j_f) / (1 - 1/r)``, N the first count with that
    below :data:`CHEB_TOL`, one more for margin. The floor F is PROBE_FLOOR, or four times
    the last three coefficients where the values' rounding puts them higher (the time's last
    digit in a turn angle, which grows with t: 1e-14 of the integrand 600 s into a ramp);
    ``(n_prior, nan)`` when the coefficients do not fall to the floor, the floor is above
    PROBE_NOISE_MAX, or the decay is slower than 1.5 a degree: the a-priori count."""
    v = np.asarray(values, dtype=float)
    n = v.shape[1] - 1
    if v.shape[0] == 0 or n < 3:
        return n_prior, float("nan")
    j = np.arange(n + 1)                     # the degrees, and the points' indices k
    w = np.ones(n + 1)
    w[0] = w[-1] = 0.5
    # a_j = (2/n) sum'' f_k T_j(x_k), x_k = -cos(pi k / n) (the points' order in the block)
    T = (2.0 / n) * ((-1.0) ** j)[:, None] * np.cos(np.pi * np.outer(j, j) / n) * w[None, :]
    T[0] *= 0.5
    T[-1] *= 0.5
    a = (T @ np.ascontiguousarray(v.transpose(1, 0, 2)).reshape(n + 1, -1)).reshape(n + 1, v.shape[0], 16)
    env = _probe_envelope(a, np.ascontiguousarray(v))
    env = np.maximum.accumulate(env[::-1])[::-1]
    # the values' own rounding (the time's last digit in a turn angle grows with t): the last
    # three coefficients are below 2^-53 by the a-priori bound, so what they show is noise
    floor = max(PROBE_FLOOR, 4.0 * env[-3])
    if floor > PROBE_NOISE_MAX:
        return n_prior, float("nan")
    below = np.flatnonzero(env <= floor)
    if below.size == 0 or below[0] == 0:
        return n_prior, float("nan")
    jf = int(below[0])
    above = np.flatnonzero(env[:jf] > floor * (PROBE_FROM / PROBE_FLOOR))
    ja = int(above[-1]) if above.size else 0
    r = (env[ja] / floor) ** (1.0 / (jf - ja))
    if not np.isfinite(r) or r < 1.5:
        return n_prior, float("nan")
    lead = 2.0 * floor / (1.0 - 1.0 / r)
    m = max(0, math.ceil(math.log(lead / CHEB_TOL) / math.log(r)))
    N = jf + m + 1
    return min(max(N, 4), n_prior), lead * r ** -(N - jf)


@numba.njit(cache=True, nogil=True)
def _probe_envelope(a, v):
    """The largest Chebyshev coefficient of each degree over probes and vectors, ``(n + 1,)``:
    ``a`` ``(n + 1, P, 16)`` the coefficients of each probe's 16 columns (``v`` ``(P, n + 1,
    16)`` their values), those of w, f, B and u relative to the vector's largest norm on the
    block (a zero vector: left out, it is exact), the quaternion's as they are."""
    nn = a.shape[0]
    env = np.zeros(nn)
    scale = np.ones(16)
    for p in range(v.shape[0]):
        for g in range(4):
            big = 0.0
            for k in range(nn):
                big = max(big, v[p, k, 3 * g] ** 2 + v[p, k, 3 * g + 1] ** 2 + v[p, k, 3 * g + 2] ** 2)
            for c in range(3 * g, 3 * g + 3):
                scale[c] = 1.0 / math.sqrt(big) if big > 0.0 else 0.0
        for j in range(nn):
            for c in range(16):
                env[j] = max(env[j], abs(a[j, p, c]) * scale[c])
    return env


def _probe_pieces(dt, t0s, durs, kinds, rates, tabs, ramps, per_kind=PROBE_PER_KIND):
    """The pieces :func:`probe_degree` probes: ``(segs, phs, first, last)`` (segment, phase or
    -1, first and last whole sample), for each kind of piece the interpolant covers (stops;
    constant-rate turns of each rate; with ``ramps`` each phase of each turn profile)
    ``per_kind`` pieces spread over the first PROBE_SPAN of the timeline: the interpolation
    error does not depend on the time (the values' rounding does, and only raises the floor),
    and so the plan of a run does not depend on its length beyond that."""
    prof_idx, ph_start, ph_n, ph_t, ph_c, prof_dur, prof_angle = tabs
    span = max(1, int(np.searchsorted(t0s, PROBE_SPAN, side="left")))
    t0s, durs, kinds, rates, prof_idx = t0s[:span], durs[:span], kinds[:span], rates[:span], prof_idx[:span]
    groups = [np.flatnonzero(kinds == 0)]
    const = np.flatnonzero((kinds != 0) & (prof_idx < 0))
    for r in np.unique(np.abs(rates[const])):
        groups.append(const[np.abs(rates[const]) == r])
    ramped = np.flatnonzero((kinds != 0) & (prof_idx >= 0)) if ramps else np.zeros(0, dtype=np.int64)
    for p in np.unique(prof_idx[ramped]):
        groups.append(ramped[prof_idx[ramped] == p])
    rows = []
    for g in groups:
        if g.size == 0:
            continue
        pick = g[np.unique(np.linspace(0, g.size - 1, min(per_kind, g.size)).round().astype(np.int64))]
        for s in pick.tolist():
            p = int(prof_idx[s])
            if kinds[s] != 0 and p >= 0:
                a, nq = int(ph_start[p]), int(ph_n[p])
                ends = np.append(ph_t[a + 1:a + nq], prof_dur[p])
                pieces = [(a + q, t0s[s] + ph_t[a + q], t0s[s] + ends[q]) for q in range(nq)]
            else:
                pieces = [(-1, t0s[s], t0s[s] + durs[s])]
            for ph, ta, tb in pieces:
                ka, kb_ = math.ceil(ta / dt - 1e-9), math.floor(tb / dt + 1e-9) - 1
                if kb_ >= ka:
                    rows.append((s, ph, ka, kb_))
    return np.asarray(rows, dtype=np.int64).reshape(-1, 4).T


def _probe_blocks(S, pieces):
    """The probe blocks of blocks of S samples, ``(kbs, segs, phs)``: of each piece
    (:func:`_probe_pieces`) the blocks holding its first, middle and last whole samples."""
    segs, phs, ka, kb = pieces
    blk = np.stack([ka // S, ((ka + kb) // 2) // S, kb // S])                    # (3, pieces)
    keep = np.ones(blk.shape, dtype=bool)
    keep[1] = blk[1] != blk[0]
    keep[2] = (blk[2] != blk[1]) & (blk[2] != blk[0])
    n = blk.shape[1]
    idx = np.broadcast_to(np.arange(n), blk.shape)[keep]
    return np.ascontiguousarray(blk[keep] * S), np.ascontiguousarray(segs[idx]), np.ascontiguousarray(phs[idx])


#: the plans and tables of the runs so far: a Monte Carlo or a benchmark simulates the same
#: motion many times, and these depend on the motion's spectrum and the sample rate only
_PLANS: dict = {}
_TABLES: dict = {}


def _array_bytes(x) -> bytes:
    """An array as key bytes: its type and shape, then its data (C order). The type as
    ``dtype.str``: the str of a dtype costs some 30 us, a per-call cost in a Monte Carlo."""
    x = np.asarray(x)
    return x.dtype.str.encode() + np.asarray(x.shape, dtype=np.int64).tobytes() + np.ascontiguousarray(x).tobytes()


def _key(*xs):
    return tuple(_array_bytes(x) if isinstance(x, np.ndarray) else float(x) for x in xs)


def _cached_plan(amp, omega, start, drift, dt, rate, seg_samples, ramps=None, degree=None, extra=b""):
    """:func:`chebyshev_plan`, once for each spectrum, rate, segment length and ramp phases (a
    few kept); with ``degree`` (the run's a-posteriori check) once for each ``extra``, the
    digest of everything the check reads."""
    key = _key(np.asarray(amp, float), np.asarray(omega, float), np.asarray(start, np.int64),
               np.asarray(drift, float), dt, rate, seg_samples,
               np.zeros((0, 4)) if ramps is None else np.asarray(ramps, float)) + (degree is not None, extra)
    if key not in _PLANS:
        if len(_PLANS) > 32:
            _PLANS.clear()
        _PLANS[key] = chebyshev_plan(amp, omega, start, drift, dt, rate, seg_samples, ramps=ramps, degree=degree)
    return _PLANS[key]


def _cached_tables(S, N, dt, omega):
    """:class:`_ChebTables`, once for each block, degree, sample interval and spectrum (read only)."""
    key = _key(S, N, dt, np.asarray(omega, float))
    if key not in _TABLES:
        if len(_TABLES) > 8:
            _TABLES.clear()
        _TABLES[key] = _ChebTables(S, N, dt, omega)
    return _TABLES[key]


class _Phasors:
    """The phasor tables of :func:`quadrature_kernel` for one run: ``exp(i omega j dt)`` for
    ``j = 0 .. PHASOR_BLOCK`` (``steps``), the Gauss-Legendre node offsets, and the block
    anchors ``exp(i (omega B b dt + phase))``, made on demand in block order from the start of
    the run, carried by ``steps[B]`` and kept at unit modulus (so the same for any chunking)."""

    def __init__(self, omega, phase, dt):
        j = np.arange(PHASOR_BLOCK + 1)[:, None] * dt
        self.steps = np.ascontiguousarray(np.stack([np.cos(omega * j), np.sin(omega * j)], -1))
        off = (1.0 + GL_X)[:, None] * (0.5 * dt)
        self.offsets = np.ascontiguousarray(np.stack([np.cos(omega * off), np.sin(omega * off)], -1))
        self.table = np.ascontiguousarray(np.stack([np.cos(phase), np.sin(phase)], -1)[None])
        self.first = 0

    def anchors_for(self, b0, b1):
        """Anchors of blocks b0 .. b1 (b0 never decreasing), ``(b1 - b0 + 1, n_components, 2)``."""
        have = self.first + len(self.table)
        if have <= b1:
            # blocks before b0 are done (keep memory bounded); the last one made carries on
            first = min(max(b0, self.first), have - 1)
            keep = self.table[first - self.first:]
            new = np.empty((b1 + 1 - first, self.table.shape[1], 2))
            new[:len(keep)] = keep
            _carry_anchors(self.steps[PHASOR_BLOCK], new, len(keep))
            self.first, self.table = first, new
        return self.table[b0 - self.first:b1 - self.first + 1]


@numba.njit(cache=True, nogil=True)
def _carry_anchors(st, tab, start):
    """``tab[b] = tab[b - 1] exp(i omega B dt)`` for b >= start, normalised to unit modulus."""
    for b in range(start, tab.shape[0]):
        for i in range(tab.shape[1]):
            a0 = tab[b - 1, i, 0]
            a1 = tab[b - 1, i, 1]
            x = a0 * st[i, 0] - a1 * st[i, 1]
            y = a0 * st[i, 1] + a1 * st[i, 0]
            h = math.hypot(x, y)
            tab[b, i, 0] = x / h
            tab[b, i, 1] = y / h


def _ramp_rows(kinds, tabs):
    """The phases of the ramped turns of a timeline as :func:`chebyshev_bound` takes them:
    distinct rows ``c1, c2, c3, d`` (coefficients from the phase's start, the sign of a turn's
    direction taken out: the bound depends on ``|theta'|``; its length)."""
    prof_idx, ph_start, ph_n, ph_t, ph_c, prof_dur, prof_angle = tabs
    used = np.unique(prof_idx[(kinds != 0) & (prof_idx >= 0)])
    rows = []
    for p in used:
        a, n = int(ph_start[p]), int(ph_n[p])
        ends = np.append(ph_t[a + 1:a + n], prof_dur[p])
        sg = 1.0 if prof_angle[p] >= 0 else -1.0
        rows.append(np.column_stack([sg * ph_c[a:a + n, 1:4], ends - ph_t[a:a + n]]))
    return np.unique(np.concatenate(rows), axis=0) if rows else np.zeros((0, 4))


def _base_arrays(base, t, lever):
    """Base state at times ``t`` as the kernels want it (contiguous arrays), through the
    motion's ``state``; the angular acceleration by 4th-order central differences if the
    motion does not give it."""
    st = base.state(t)
    dw = getattr(st, "dw_nb_b", None)
    if dw is None:
        if np.any(lever):
            h = 1e-3
            w = [base.state(t + k * h).w_nb_b for k in (-2, -1, 1, 2)]
            dw = (w[0] - 8 * w[1] + 8 * w[2] - w[3]) / (12 * h)
        else:
            dw = np.zeros((len(t), 3))
    c = np.ascontiguousarray
    return (c(st.mat_nb, dtype=float), c(st.w_nb_b, dtype=float), c(dw, dtype=float), c(st.pos_n, dtype=float),
            c(st.vel_n, dtype=float), c(st.acc_n, dtype=float))


class QuadraturePath:
    """The simulator's general path for one run: ``ideal(k0, m, integ, q, lab, turn)`` fills the
    ideal integrals, end attitudes, labels and turn numbers of samples k0 .. k0+m-1 (chunks in
    order). A moored ship and a turntable base take the block Chebyshev :func:`cheb_kernel`
    where its bound holds (``plan``: block samples, points, bound; None otherwise or with
    ``method="direct"``); a static base, and those, else the one-pass
    :func:`quadrature_kernel`; any other :class:`rins_cal.motion.BaseMotion` the node arrays
    (:func:`nodes_kernel`, its ``state`` at the nodes, :func:`base_vectors_kernel`,
    :func:`ideal_kernel`). ``threads`` 2: each chunk in two halves on two threads (the
    kernels release the GIL; samples are independent, so the data do not depend on it).

    ``tabs`` are the timeline's flat turn-profile tables (:func:`rins_cal.simulate._phase_tables`);
    ``vecs_b`` the static base's vectors (w_ie, -g, B, unit g direction, in b) and ``mat_nb``
    its attitude (used when ``base`` is None); ``site`` and ``field_n`` the truth of a moving base."""

    def __init__(self, timeline, tabs, base, vecs_b, mat_nb, lever, site, field_n, dt, chunk, threads,
                 method="auto"):
        if method not in ("auto", "direct"):
            raise ValueError(f"method must be 'auto' or 'direct', got {method!r}")
        self.tl, self.base, self.dt = timeline, base, dt
        self.tabs = tabs
        self.kinds = timeline.kind.astype(np.int8)
        self.mat_bs0 = np.ascontiguousarray(timeline.mat_bs0, dtype=float)
        self.axes = np.ascontiguousarray(timeline.axis_b, dtype=float)
        fb = getattr(timeline, "field_b", None)
        self.coil = np.ascontiguousarray(fb, dtype=float) if fb is not None else np.zeros((len(timeline), 3))
        self.labels = timeline.label.astype(np.int8)
        self.turns = timeline.turn.astype(np.int16)
        self.lever = np.ascontiguousarray(lever, dtype=float)
        self.gpool = ThreadPoolExecutor(max_workers=1) if threads > 1 else None
        self.vec0 = np.ascontiguousarray(np.asarray(vecs_b, dtype=float)[None])
        # a scheme visits few attitudes: convert each distinct one (bit pattern) once
        _, first, inv = np.unique(self.mat_bs0.reshape(-1, 9).view(np.dtype((np.void, 72))).ravel(),
                                  return_index=True, return_inverse=True)
        self.q_bs0 = np.ascontiguousarray(mat_to_quat(self.mat_bs0[first])[inv.ravel()])
        self.q_nb0 = np.ascontiguousarray(mat_to_quat(np.asarray(mat_nb, dtype=float)))
        if base is None:
            self.geo = (0.0, 0.0, 1.0, 0.0, 1.0, 1.0, np.zeros(3))
        else:
            # the truth's frame: the local level at the IMU centre (base_vectors_kernel)
            m0, n0 = (float(x) for x in earth.principal_radii(site.lat, site.alt))
            self.geo = (site.lat, float(np.sin(site.lat)), float(np.cos(site.lat)), site.alt, m0,
                        n0 * float(np.cos(site.lat)), np.ascontiguousarray(field_n, dtype=float))
        self.channels = _channel_tables(base) if base is not None else None
        self.fused = base is None or self.channels is not None
        if self.channels is not None:
            bkind, amp, omega, phase, start, drift, mean, hm = self.channels
            self.phasors = _Phasors(omega, phase, dt)
            self.bkind = bkind
        else:
            self.bkind = 0
            omega = amp = np.zeros(0)
            start, drift, mean, hm = np.zeros(7, dtype=np.int64), np.zeros(6), np.eye(3), np.eye(3)
            self.phasors = _Phasors(omega, amp, dt)
        self.ch_args = (amp, omega, start, drift, mean, hm)
        # a moored ship or a turntable base: the block Chebyshev interpolant where its bound holds
        self.plan = None
        self.ramps = False
        if self.channels is not None and method == "auto":
            const = (self.kinds != 0) & (tabs[0] < 0)
            rate = float(np.max(np.abs(timeline.rate[const]))) if np.any(const) else 0.0
            seg_samples = float(np.mean(timeline.duration)) / dt if len(timeline) else np.inf
            ramps = _ramp_rows(self.kinds, tabs)
            # the ramped turns' phases too where a plan covers them (else the direct kernel's); the
            # a-priori degree lowered to what this run's functions need (probe_degree)
            digest = self._probe_digest()
            self.plan = _cached_plan(amp, omega, start, drift, dt, rate, seg_samples, ramps, self._degree(True),
                                     digest) if len(ramps) else None
            self.ramps = self.plan is not None
            if self.plan is None:
                self.plan = _cached_plan(amp, omega, start, drift, dt, rate, seg_samples, None, self._degree(False),
                                         digest)
            if self.plan is not None:
                self.cheb = _cached_tables(self.plan[0], self.plan[1], dt, omega)
        if not self.fused:
            prof_idx, ph_start, ph_n, ph_t = tabs[:4]
            bnd = [timeline.t0]
            for s_ in np.flatnonzero(prof_idx >= 0):
                p_ = prof_idx[s_]
                bnd.append(timeline.t0[s_] + ph_t[ph_start[p_]:ph_start[p_] + ph_n[p_]])
            self.boundaries = np.sort(np.concatenate(bnd))
            self.seg_first = np.empty(chunk, dtype=np.int64)
            self.node_ptr = np.empty(chunk + 1, dtype=np.int64)
            self.scratch = np.empty((chunk, 2, 3, 3))
            self.seg_state = np.zeros(1, dtype=np.int64)
            self.cap = -1

    def _probe_args(self):
        """:func:`probe_kernel`'s tables of this run (after the block, node and anchor arguments)."""
        tl = self.tl
        prof_idx, ph_start, ph_n, ph_t, ph_c, prof_dur, prof_angle = self.tabs
        amp, omega, start, drift, mean, hm = self.ch_args
        c = np.ascontiguousarray
        return ((c(tl.t0, dtype=float), self.kinds, c(tl.rate, dtype=float), self.axes, self.mat_bs0, self.q_bs0,
                 self.coil, c(ph_t), c(ph_c), c(prof_idx), c(prof_dur), c(prof_angle)),
                (amp, omega, start, drift, mean, hm, self.lever, *self.geo[:6], self.geo[6]))

    def _probe_digest(self):
        """A digest of everything :meth:`_degree` reads (the plan's cache key)."""
        h = hashlib.blake2b(digest_size=16)
        tl_args, base_args = self._probe_args()
        for x in (*tl_args, *base_args, self.channels[3], np.asarray(self.tl.duration, dtype=float),
                  np.asarray(self.dt)):
            h.update(_array_bytes(x))
        return h.digest()

    def _degree(self, ramps):
        """``degree(S, N)`` of :func:`chebyshev_plan` for this run: the integrand and attitude
        at the N a-priori points of its probe blocks (:func:`_probe_blocks`,
        :func:`probe_kernel`), and the count they need (:func:`probe_degree`)."""
        dt = self.dt

        @functools.cache
        def pieces():                        # only where the plan is not cached: made on the first call
            return _probe_pieces(dt, self.tl.t0, self.tl.duration, self.kinds, self.tl.rate, self.tabs, ramps)

        def degree(S, n_prior):
            kbs, segs, phs = _probe_blocks(S, pieces())
            if kbs.size == 0:
                return n_prior, float("nan")
            tl_args, base_args = self._probe_args()
            omega = self.ch_args[1]
            tau, off = _cheb_points(S, n_prior, dt, omega)
            # each block's anchor exp(i (omega B b dt + phase)) directly (the run's carries it)
            phase = np.asarray(self.channels[3], dtype=float)
            ang = np.multiply.outer((kbs // PHASOR_BLOCK) * (PHASOR_BLOCK * dt), omega) + phase[None, :]
            anchors = np.ascontiguousarray(np.stack([np.cos(ang), np.sin(ang)], -1))
            out = np.empty((kbs.size, n_prior, 16))
            probe_kernel(kbs, segs, phs, anchors, dt, *tl_args, self.bkind, self.phasors.steps, off, tau,
                         *base_args, out)
            return probe_degree(out, n_prior)
        return degree

    def _node_arrays(self, cap):
        if cap > self.cap:
            self.cap = cap
            self.arrays = (np.empty(cap), np.empty(cap), np.empty(cap, dtype=np.int64), np.empty(cap, dtype=np.int64),
                           np.empty((cap, 4, 3)))
        return self.arrays

    def _cheb_tabs(self):
        """The read-only arrays of :func:`cheb_kernel`, one copy for each thread: numba counts
        references to the arrays a kernel passes to its helpers with atomic operations, and on
        arrays both threads share those cost more than the arithmetic."""
        if getattr(self, "_tabs", None) is None:
            tl, cb = self.tl, self.cheb
            prof_idx, ph_start, ph_n, ph_t, ph_c, prof_dur, prof_angle = self.tabs
            amp, omega, start, drift, mean, hm = self.ch_args
            timeline = (tl.t0, tl.duration, self.kinds, tl.rate, self.axes, self.mat_bs0, self.q_bs0, self.coil,
                        ph_start, ph_n, ph_t, ph_c, prof_idx, prof_dur, prof_angle, self.labels, self.turns)
            tables = (self.phasors.steps, cb.off, cb.tau, cb.u_int, cb.d_int, cb.u_end, cb.d_end, amp, omega, start, drift, mean, hm,
                      self.lever)
            # the field; the direct kernel's steps, offsets, static vectors and attitude, rule
            rest = (self.geo[6], self.phasors.steps, self.phasors.offsets, self.vec0, self.q_nb0, GL_X, GL_W)
            self._tabs = [tuple(tuple(np.ascontiguousarray(x).copy() for x in grp) for grp in (timeline, tables, rest))
                          for _ in range(2)]
        return self._tabs

    @staticmethod
    def chunks(n, chunk):
        """``(k0, m)`` of the chunks of n samples for a caller that overlaps a chunk's other work
        with the next chunk's ideal increments: chunks of ``chunk`` samples, the rest split so that
        the last (whose other work overlaps nothing) is at most an eighth of a chunk."""
        out = [(k0, min(chunk, n - k0)) for k0 in range(0, n, chunk)]
        k0, m = out[-1]
        tail = max(1, chunk // 8)
        if len(out) > 1 and m > tail:
            out[-1:] = [(k0, m - tail), (k0 + m - tail, tail)]
        return out

    def parts(self, k0, m, integ, q, lab, turn):
        """:meth:`ideal` as one or two callables: this call does what must go in chunk order
        (the block anchors), the callables the rest, in any order and on any threads (the two
        halves of the block Chebyshev path, :meth:`_cheb_calls`; the other paths one call)."""
        if self.plan is None:
            return [functools.partial(self.ideal, k0, m, integ, q, lab, turn)]
        return [functools.partial(*c) for c in self._cheb_calls(k0, m, integ, q, lab, turn, split=True)]

    def _cheb_calls(self, k0, m, integ, q, lab, turn, split=None):
        """The :func:`cheb_kernel` calls of samples k0 .. k0+m-1: two parts meeting at the block
        boundary nearest after half of them (no block evaluated twice) with a second thread (or
        ``split``), else one."""
        dt, S = self.dt, self.plan[0]
        ab0 = ((k0 // S) * S) // PHASOR_BLOCK
        anchors = self.phasors.anchors_for(ab0, (k0 + m - 1) // PHASOR_BLOCK)
        parts = [(0, m)]
        if self.gpool is not None if split is None else split:
            cut = -(-(k0 + m // 2) // S) * S - k0
            if 0 < cut < m:
                parts = [(0, cut), (cut, m)]
        return [(self._cheb_part, i, k0 + a, b - a, ab0, anchors if i == len(parts) - 1 else anchors.copy(),
                 integ[a:b], q[a:b], lab[a:b], turn[a:b]) for i, (a, b) in enumerate(parts)]

    def _cheb_part(self, i, k0, m, ab0, anchors, integ, q, lab, turn):
        """:func:`cheb_kernel` on samples k0 .. k0+m-1 with thread i's tables, then the direct
        kernel on the runs of samples it leaves (cut by a boundary, ramped turns)."""
        tl, tb, rest = self._cheb_tabs()[i]
        direct = np.empty(m, dtype=np.bool_)
        cheb_kernel(k0, m, self.dt, *tl, self.bkind, self.plan[0], ab0, anchors, *tb, *self.geo[:6], rest[0],
                    integ, q, lab, turn, direct, self.ramps)
        if not direct.any():
            return
        edges = np.flatnonzero(np.diff(np.concatenate([[False], direct, [False]]).astype(np.int8)))
        steps, offsets, vec0, q_nb0, gl_x, gl_w = rest[1:]
        amp, omega, start, drift, mean, hm, lever = tb[-7:]
        for a, b in zip(edges[::2], edges[1::2]):
            k = k0 + int(a)
            quadrature_kernel(k, int(b - a), self.dt, *tl, self.bkind, vec0, q_nb0,
                              anchors[k // PHASOR_BLOCK - ab0:], steps, offsets, amp, omega, start, drift, mean,
                              hm, lever, *self.geo[:6], rest[0], gl_x, gl_w, integ[a:b], q[a:b], lab[a:b], turn[a:b])

    def ideal(self, k0, m, integ, q, lab, turn):
        tl, dt = self.tl, self.dt
        prof_idx, ph_start, ph_n, ph_t, ph_c, prof_dur, prof_angle = self.tabs
        halves = [(0, m)] if self.gpool is None else [(0, m // 2), (m // 2, m)]
        if self.plan is not None:
            _halves(self.gpool, self._cheb_calls(k0, m, integ, q, lab, turn))
            return
        if self.fused:
            ph = self.phasors
            anchors = ph.anchors_for(k0 // PHASOR_BLOCK, (k0 + m - 1) // PHASOR_BLOCK)
            amp, omega, start, drift, mean, hm = self.ch_args
            _halves(self.gpool, [
                (quadrature_kernel, k0 + a, b - a, dt, tl.t0, tl.duration, self.kinds, tl.rate, self.axes,
                 self.mat_bs0, self.q_bs0, self.coil, ph_start, ph_n, ph_t, ph_c, prof_idx, prof_dur, prof_angle,
                 self.labels, self.turns, self.bkind, self.vec0, self.q_nb0,
                 anchors[(k0 + a) // PHASOR_BLOCK - k0 // PHASOR_BLOCK:], ph.steps, ph.offsets, amp, omega, start,
                 drift, mean, hm, self.lever, *self.geo, GL_X, GL_W, integ[a:b], q[a:b], lab[a:b], turn[a:b])
                for a, b in halves if b > a])
            return
        cap = node_capacity(m, k0 * dt, (k0 + m) * dt, self.boundaries)
        nodes_t, nodes_w, nodes_seg, nodes_ph, vec_all = self._node_arrays(cap)
        node_ptr, seg_first = self.node_ptr, self.seg_first
        nn = nodes_kernel(k0, m, dt, tl.t0, tl.duration, self.kinds, prof_idx, ph_start, ph_n, ph_t,
                          GL_X, GL_W, nodes_t, nodes_w, nodes_seg, nodes_ph, node_ptr, seg_first, self.seg_state)
        t_ends = (np.arange(k0, k0 + m) + 1.0) * dt
        arrs = _base_arrays(self.base, np.concatenate([nodes_t[:nn], t_ends]), self.lever)
        e_mat = np.ascontiguousarray(arrs[0][nn:])
        vec = vec_all[:nn]
        cut = [(node_ptr[a], node_ptr[b]) for a, b in halves]
        _halves(self.gpool, [(base_vectors_kernel, *(x[a:b] for x in arrs), self.lever, *self.geo, vec[a:b])
                             for a, b in cut if b > a])
        _halves(self.gpool, [
            (ideal_kernel, k0 + a, b - a, dt, nodes_t, nodes_w, nodes_seg, nodes_ph, node_ptr[a:], seg_first[a:],
             tl.t0, self.kinds, tl.rate, self.axes, self.mat_bs0, self.coil, ph_start, ph_n, ph_t, ph_c,
             prof_idx, prof_dur, prof_angle, True, vec, e_mat[a:], integ[a:b], q[a:b],
             lab[a:b], turn[a:b], self.labels, self.turns, self.scratch[a:b])
            for a, b in halves if b > a])

    def close(self):
        if self.gpool is not None:
            self.gpool.shutdown()
