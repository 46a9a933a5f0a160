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

Kernels: :func:`nodes_kernel` (the nodes), the base state at the nodes (a moored ship by
:func:`moored_nodes_kernel`, block phasors, no sine per component and node; any other
motion through its ``state``), :func:`base_vectors_kernel` (the physics above),
:func:`ideal_kernel` (the gimbal and the quadrature), :func:`errors_kernel` (the sensor
errors, in sample order). The first three compute every sample (node) alone and release the
GIL: the simulator runs them on two halves of a chunk on two threads, and the data do not
depend on the number of threads (numba's ``prange`` would do the same but triples the
compile time).
"""
from __future__ import annotations

import math

import numba
import numpy as np

from . import earth

__all__ = ["GL_X", "GL_W", "node_capacity", "nodes_kernel", "base_vectors_kernel", "ideal_kernel",
           "errors_kernel", "moored_nodes_kernel", "PHASOR_BLOCK"]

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
            s_end = t0s[seg] + durs[seg] if seg + 1 < nseg else 1e300
            lim = s_end
            cut_phase = False
            if ph >= 0:
                p = prof_idx[seg]
                if ph < ph_start[p] + ph_n[p] - 1:
                    b = t0s[seg] + ph_t[ph + 1]
                    if b < lim:
                        lim = b
                        cut_phase = True
            if tb <= lim:
                t_hi = tb
                h = dt if t == ta else tb - t
            else:
                t_hi = lim
                h = t_hi - t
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
            if cut_phase:
                ph += 1
            else:
                if seg + 1 >= nseg:
                    break
                seg += 1
                ph = -1
                if kinds[seg] != 0 and prof_idx[seg] >= 0:
                    ph = ph_start[prof_idx[seg]]
        node_ptr[j + 1] = nn
    seg_state[0] = seg
    return nn


@numba.njit(cache=True, nogil=True, inline="always")
def _angle(seg, ph, t, t0s, kinds, rates, ph_t, ph_c, prof_idx, prof_dur, prof_angle):
    """(theta, theta') of the turn of segment ``seg`` at time t (0, 0 in a stop)."""
    if kinds[seg] == 0:
        return 0.0, 0.0
    tau = t - t0s[seg]
    p = prof_idx[seg]
    if p < 0:
        return rates[seg] * tau, rates[seg]
    if tau >= prof_dur[p]:
        return prof_angle[p], 0.0
    x = tau - ph_t[ph]
    c0 = ph_c[ph, 0]
    c1 = ph_c[ph, 1]
    c2 = ph_c[ph, 2]
    c3 = ph_c[ph, 3]
    return c0 + x * (c1 + x * (c2 + x * c3)), c1 + x * (2.0 * c2 + 3.0 * x * c3)


@numba.njit(cache=True, nogil=True, inline="always")
def _quat(m, q):
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd)."""
    tr = m[0, 0] + m[1, 1] + m[2, 2]
    if tr >= m[0, 0] and tr >= m[1, 1] and tr >= m[2, 2]:
        s = math.sqrt(1.0 + tr) * 2.0
        q[0] = 0.25 * s; q[1] = (m[2, 1] - m[1, 2]) / s; q[2] = (m[0, 2] - m[2, 0]) / s; q[3] = (m[1, 0] - m[0, 1]) / s
    elif m[0, 0] >= m[1, 1] and m[0, 0] >= m[2, 2]:
        s = math.sqrt(1.0 + m[0, 0] - m[1, 1] - m[2, 2]) * 2.0
        q[0] = (m[2, 1] - m[1, 2]) / s; q[1] = 0.25 * s; q[2] = (m[0, 1] + m[1, 0]) / s; q[3] = (m[0, 2] + m[2, 0]) / s
    elif m[1, 1] >= m[2, 2]:
        s = math.sqrt(1.0 + m[1, 1] - m[0, 0] - m[2, 2]) * 2.0
        q[0] = (m[0, 2] - m[2, 0]) / s; q[1] = (m[0, 1] + m[1, 0]) / s; q[2] = 0.25 * s; q[3] = (m[1, 2] + m[2, 1]) / s
    else:
        s = math.sqrt(1.0 + m[2, 2] - m[0, 0] - m[1, 1]) * 2.0
        q[0] = (m[1, 0] - m[0, 1]) / s; q[1] = (m[0, 2] + m[2, 0]) / s; q[2] = (m[1, 2] + m[2, 1]) / s; q[3] = 0.25 * s
    sg = -1.0 if q[0] < 0 else 1.0
    nrm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    for i in range(4):
        q[i] *= sg / nrm


# WGS-84 constants of rins_cal.earth, as plain floats for the kernels
_A = earth.A
_E2 = earth.E2
_F = earth.F
_M = earth._M
_RATE = earth.RATE
_GE = earth.GAMMA_E
_KS = earth.K_SOMIGLIANA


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
        d = pN / m0
        h = h0 + pU
        lat_d = vN / m0
        lat_dd = aN / m0
        lon_d = vE / n0c0
        lon_dd = aE / n0c0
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
            out[i, 0, a] = b_mat[i, 0, a] * wi0 + b_mat[i, 1, a] * wi1 + b_mat[i, 2, a] * wi2 + b_w[i, a]
            out[i, 1, a] = b_mat[i, 0, a] * fE + b_mat[i, 1, a] * fN + b_mat[i, 2, a] * fU
            out[i, 2, a] = b_mat[i, 0, a] * field_n[0] + b_mat[i, 1, a] * field_n[1] + b_mat[i, 2, a] * field_n[2]
            out[i, 3, a] = -b_mat[i, 2, a]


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
                    ad = a0 * x0 + a1 * x1 + a2 * x2
                    y0 = a0 * ad + (x0 - a0 * ad) * c - (a1 * x2 - a2 * x1) * s
                    y1 = a1 * ad + (x1 - a1 * ad) * c - (a2 * x0 - a0 * x2) * s
                    y2 = a2 * ad + (x2 - a2 * ad) * c - (a0 * x1 - a1 * x0) * s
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
        _quat(mat_ns, q_out[j])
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


@numba.njit(cache=True, nogil=True)
def errors_kernel(m, dt, integ, gm, bg, sm_b, gth, tau_state, decay, tau_c, am, ba, rng_g, sg, rng_a, sa,
                  dth_out, dv_out):
    """The deterministic errors, the thermal lag (exact for a constant mean gravity direction
    over the interval) and the white noise (three draws a sample of each generator, in axis
    order: numpy's ``standard_normal((m, 3))``) on the ideal integrals, in sample order."""
    tmp = np.zeros(3)
    for j in range(m):
        if tau_c > 0.0:
            for c in range(3):
                u = integ[j, 3, c] / dt
                tau0 = tau_state[c]
                tmp[c] = u * dt + (tau0 - u) * (1.0 - decay) * tau_c
                tau_state[c] = u + (tau0 - u) * decay
        else:
            for c in range(3):
                tmp[c] = integ[j, 3, c]
        w0 = integ[j, 0, 0]
        w1 = integ[j, 0, 1]
        w2 = integ[j, 0, 2]
        for c in range(3):
            dth_out[j, c] = (gm[c, 0] * w0 + gm[c, 1] * w1 + gm[c, 2] * w2 + bg[c] * dt
                             + sm_b[c, 0] * integ[j, 2, 0] + sm_b[c, 1] * integ[j, 2, 1] + sm_b[c, 2] * integ[j, 2, 2]
                             + gth[c, 0] * tmp[0] + gth[c, 1] * tmp[1] + gth[c, 2] * tmp[2]
                             + (rng_g.standard_normal() * sg if sg > 0.0 else 0.0))
            dv_out[j, c] = (am[c, 0] * integ[j, 1, 0] + am[c, 1] * integ[j, 1, 1] + am[c, 2] * integ[j, 1, 2]
                            + ba[c] * dt + (rng_a.standard_normal() * sa if sa > 0.0 else 0.0))


@numba.njit(cache=True, nogil=True, inline="always")
def _sincos(x):
    """(sin x, cos x): Taylor series to x^17 / x^16 for |x| <= 0.8 (truncation below 1e-19
    relative; Horner round-off of an ulp or two), libm beyond. The roll, pitch and yaw of a
    moored ship stay within 30 deg."""
    if abs(x) > 0.8:
        return math.sin(x), math.cos(x)
    z = x * x
    s = x * (1.0 + z * (-1.0 / 6.0 + z * (1.0 / 120.0 + z * (-1.0 / 5040.0 + z * (1.0 / 362880.0 + z * (
        -1.0 / 39916800.0 + z * (1.0 / 6227020800.0 + z * (-1.0 / 1307674368000.0 + z / 355687428096000.0))))))))
    c = 1.0 + z * (-0.5 + z * (1.0 / 24.0 + z * (-1.0 / 720.0 + z * (1.0 / 40320.0 + z * (-1.0 / 3628800.0 + z * (
        1.0 / 479001600.0 + z * (-1.0 / 87178291200.0 + z / 20922789888000.0)))))))
    return s, c


@numba.njit(cache=True, nogil=True, inline="always")
def _moored_from_channels(ch, mean, hm, n, mat, w, dw, pos, vel, acc):
    """The formulas of ``MooredMotion.state``: ``mat_nb = mean Rz(-yaw) Rx(pitch) Ry(roll)``,
    ``w_nb_b = Ry^T (Rx^T e3 (-yaw') + e1 pitch') + e2 roll'`` and its derivative, the centre's
    displacement ``hm (sway, surge, heave)`` and its derivatives (``hm`` the mean heading's
    rotation), at row n, from the six channels ``ch`` (yaw, pitch, roll, sway, surge, heave)
    x (value, first and second derivative). With ``w`` of length 0 only the attitude."""
    sy, cy = _sincos(ch[0, 0])
    sp, cp = _sincos(ch[1, 0])
    sr, cr = _sincos(ch[2, 0])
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
    if w.shape[0] == 0:
        return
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


#: samples per block of the moored evaluator's phasor tables
PHASOR_BLOCK = 256


@numba.njit(cache=True, nogil=True)
def moored_nodes_kernel(k0, m, node_ptr, nodes_t, dt, anchors, steps, offsets, camp, comega, cphase, cstart,
                        mean, hm, mat, w, dw, pos, vel, acc, e_mat, scratch):
    """The moored ship's state at the quadrature nodes of samples k0 .. k0+m-1 (and its
    attitude at their ends) without a sine per component and node: the phasor of component
    i at the start of sample k is ``anchors[b, i] * steps[k - b B, i]`` (b the block of k,
    ``B = PHASOR_BLOCK``; ``steps[j] = exp(i omega j dt)`` and the anchors
    ``exp(i (omega B b dt + phase))`` carried block to block by ``steps[B]``, so the phases
    stay consistent along the run), at a node of a whole-sample piece times
    ``offsets[q, i] = exp(i omega dt (1 + x_q) / 2)`` (x_q the Gauss-Legendre abscissae), at
    the end times ``steps[1]``; a node of a split sample (segment or phase boundary) is
    evaluated directly from its time. Components are ordered by channel (yaw, pitch, roll,
    sway, surge, heave), channel c's being ``cstart[c] .. cstart[c + 1]``; ``anchors`` row 0
    is the block of k0. Each sample is independent of the others: the result does not
    depend on how they are split between threads. Complex numbers as (re, im) pairs; ``scratch``
    ``(m, 6 + 2 n_components, 3)`` working space."""
    nc = camp.shape[0]
    b0 = k0 // PHASOR_BLOCK
    no = np.empty((0, 3))
    for j in range(m):
        k = k0 + j
        b = k // PHASOR_BLOCK - b0
        r = k - (k // PHASOR_BLOCK) * PHASOR_BLOCK
        sc = scratch[j]
        ch = sc[:6]
        nd0 = node_ptr[j]
        nnd = node_ptr[j + 1] - nd0
        ta = k * dt
        # the phasors at the sample start, once (rows 6.. of the scratch: re, im in columns 0, 1)
        for i in range(nc):
            sc[6 + i, 0] = anchors[b, i, 0] * steps[r, i, 0] - anchors[b, i, 1] * steps[r, i, 1]
            sc[6 + i, 1] = anchors[b, i, 0] * steps[r, i, 1] + anchors[b, i, 1] * steps[r, i, 0]
        for q in range(nnd + 1):
            for c in range(6):
                v0 = 0.0
                v1 = 0.0
                v2 = 0.0
                for i in range(cstart[c], cstart[c + 1]):
                    pr = sc[6 + i, 0]
                    pi = sc[6 + i, 1]
                    if q == nnd:                                   # the sample end
                        er = steps[1, i, 0]
                        ei = steps[1, i, 1]
                    elif nnd == 3:
                        er = offsets[q, i, 0]
                        ei = offsets[q, i, 1]
                    else:
                        tau = nodes_t[nd0 + q] - ta
                        ei = math.sin(comega[i] * tau)
                        er = math.cos(comega[i] * tau)
                    # a sin(w t + p) and its derivatives from the phasor (cos, sin) of w t + p
                    sn = pr * ei + pi * er
                    aw = camp[i] * comega[i]
                    v0 += camp[i] * sn
                    v1 += aw * (pr * er - pi * ei)
                    v2 -= aw * comega[i] * sn
                ch[c, 0] = v0
                ch[c, 1] = v1
                ch[c, 2] = v2
            if q == nnd:
                _moored_from_channels(ch, mean, hm, j, e_mat, no, no, no, no, no)
            else:
                _moored_from_channels(ch, mean, hm, nd0 + q, mat, w, dw, pos, vel, acc)
