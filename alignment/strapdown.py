"""A compact strapdown step for the alignment filter (static site, known position).

Per IMU sample, with the bias estimates removed from the increments:

* coning and sculling by the two-sample corrections of the previous interval, and the
  rotation of the velocity increment to second order (the IMU turns 0.6 deg a sample at
  6 deg/s and 10 Hz, where the omitted dtheta x (dtheta x dv) / 6 alone would leave
  about 0.1 m/s an hour):
  alpha = dtheta + dtheta_p x dtheta / 12,
  dv_s = dv + dtheta x dv / 2 + dtheta x (dtheta x dv) / 6 + (dtheta_p x dv + dv_p x dtheta) / 12;
* attitude q_ns <- q(-w_in dt) * q_ns * q(alpha), w_in = w_ie + w_en(v);
* velocity v += (I - [w_in dt x] / 2) C_ns dv_s + (g_n - (2 w_ie + w_en) x v) dt.

The two-sample corrections assume the rate and specific force change smoothly. The
gimbal starts and stops a turn abruptly (in the simulator, within one sample), and a
correction across that step would book a spurious r h^2 (f x a) / 12 (0.8 mm/s at
6 deg/s, 10 Hz) for the whole turn; the gimbal schedule is known, so the corrections
are skipped on the samples where its rate changes (``jump``).

Position is held at the known site (normal gravity, no height channel): the alignment
has zero-velocity measurements every block, so the velocity never grows far.
Along the way the kernel sums ``S0 = Int C_ns dt`` and ``S1 = Int (T - tau) C_ns dtau``
over the block, which the filter needs for the time-varying transition while the IMU
turns (see :mod:`alignment.model`). Only this loop is compiled (numba).
"""
from __future__ import annotations

import math

import numpy as np

from rins_cal.jit import numba

__all__ = ["strapdown_block", "quat_to_dcm", "correct_attitude"]


@numba.njit(cache=True, inline="always")
def _qmul(a, b, out):
    out[0] = a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3]
    out[1] = a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2]
    out[2] = a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1]
    out[3] = a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0]


@numba.njit(cache=True, inline="always")
def _rv_quat(x, y, z, out):
    th2 = x * x + y * y + z * z
    if th2 < 1e-12:
        c = 1.0 - th2 / 8.0
        s = 0.5 - th2 / 48.0
    else:
        th = math.sqrt(th2)
        c = math.cos(0.5 * th)
        s = math.sin(0.5 * th) / th
    out[0] = c
    out[1] = s * x
    out[2] = s * y
    out[3] = s * z


@numba.njit(cache=True)
def quat_to_dcm(q, c):
    w, x, y, z = q[0], q[1], q[2], q[3]
    c[0, 0] = 1 - 2 * (y * y + z * z)
    c[0, 1] = 2 * (x * y - w * z)
    c[0, 2] = 2 * (x * z + w * y)
    c[1, 0] = 2 * (x * y + w * z)
    c[1, 1] = 1 - 2 * (x * x + z * z)
    c[1, 2] = 2 * (y * z - w * x)
    c[2, 0] = 2 * (x * z - w * y)
    c[2, 1] = 2 * (y * z + w * x)
    c[2, 2] = 1 - 2 * (x * x + y * y)


@numba.njit(cache=True)
def strapdown_block(dtheta, dv, jump, i0, m, dt, q, v, prev, bg, ba, mg, ma, w_ie, g_n, inv_rn, inv_re, tan_lat,
                    s0, s1, gg, ga, pos):
    """Integrate samples ``i0 .. i0+m-1`` in place on ``q`` (4,), ``v`` (3,) and
    ``prev`` (6,: previous compensated dtheta, dv). The increments are compensated as
    ``mg @ (dtheta - bg dt)`` and ``ma @ (dv - ba dt)`` (``mg``, ``ma`` = (I + M)^-1 of the
    estimated scale factor and misalignment). Writes ``s0``, ``s1`` (3, 3) and
    ``gg[0, i, j] = sum C[:, i] dtheta_j``, ``gg[1, i, j]`` the same weighted by T - tau
    (``ga``: with dv_j), the couplings of the systematic states.
    ``jump[k]`` is 1 where the gimbal rate changes at or inside sample k: there the
    two-sample corrections, which assume a smooth rate, are skipped. ``pos`` (3,) accumulates
    the computed displacement Int v dt (trapezoidal rule per sample, n frame, m): the
    mooring-position measurement's computed position."""
    T = m * dt
    qa = np.empty(4)
    qb = np.empty(4)
    qt = np.empty(4)
    c0 = np.empty((3, 3))
    c1 = np.empty((3, 3))
    cm = np.empty((3, 3))
    for r in range(3):
        for c in range(3):
            s0[r, c] = 0.0
            s1[r, c] = 0.0
    gg[:] = 0.0
    ga[:] = 0.0
    quat_to_dcm(q, c0)
    for j in range(m):
        k = i0 + j
        e0 = dtheta[k, 0] - bg[0] * dt
        e1 = dtheta[k, 1] - bg[1] * dt
        e2 = dtheta[k, 2] - bg[2] * dt
        a0 = mg[0, 0] * e0 + mg[0, 1] * e1 + mg[0, 2] * e2
        a1 = mg[1, 0] * e0 + mg[1, 1] * e1 + mg[1, 2] * e2
        a2 = mg[2, 0] * e0 + mg[2, 1] * e1 + mg[2, 2] * e2
        e0 = dv[k, 0] - ba[0] * dt
        e1 = dv[k, 1] - ba[1] * dt
        e2 = dv[k, 2] - ba[2] * dt
        u0 = ma[0, 0] * e0 + ma[0, 1] * e1 + ma[0, 2] * e2
        u1 = ma[1, 0] * e0 + ma[1, 1] * e1 + ma[1, 2] * e2
        u2 = ma[2, 0] * e0 + ma[2, 1] * e1 + ma[2, 2] * e2
        if jump[k]:
            p0, p1, p2, p3, p4, p5 = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        else:
            p0, p1, p2, p3, p4, p5 = prev[0], prev[1], prev[2], prev[3], prev[4], prev[5]
        # coning
        al0 = a0 + (p1 * a2 - p2 * a1) / 12.0
        al1 = a1 + (p2 * a0 - p0 * a2) / 12.0
        al2 = a2 + (p0 * a1 - p1 * a0) / 12.0
        # rotation (to second order) and sculling of the velocity increment
        r0 = a1 * u2 - a2 * u1
        r1 = a2 * u0 - a0 * u2
        r2 = a0 * u1 - a1 * u0
        x0 = u0 + 0.5 * r0 + (a1 * r2 - a2 * r1) / 6.0 + ((p1 * u2 - p2 * u1) + (p4 * a2 - p5 * a1)) / 12.0
        x1 = u1 + 0.5 * r1 + (a2 * r0 - a0 * r2) / 6.0 + ((p2 * u0 - p0 * u2) + (p5 * a0 - p3 * a2)) / 12.0
        x2 = u2 + 0.5 * r2 + (a0 * r1 - a1 * r0) / 6.0 + ((p0 * u1 - p1 * u0) + (p3 * a1 - p4 * a0)) / 12.0
        prev[0], prev[1], prev[2], prev[3], prev[4], prev[5] = a0, a1, a2, u0, u1, u2
        # navigation-frame rate (Earth + transport)
        we0 = w_ie[0] - v[1] * inv_rn
        we1 = w_ie[1] + v[0] * inv_re
        we2 = w_ie[2] + v[0] * tan_lat * inv_re
        z0 = we0 * dt
        z1 = we1 * dt
        z2 = we2 * dt
        # velocity: (I - [z x]/2) C x
        y0 = c0[0, 0] * x0 + c0[0, 1] * x1 + c0[0, 2] * x2
        y1 = c0[1, 0] * x0 + c0[1, 1] * x1 + c0[1, 2] * x2
        y2 = c0[2, 0] * x0 + c0[2, 1] * x1 + c0[2, 2] * x2
        d0 = y0 - 0.5 * (z1 * y2 - z2 * y1)
        d1 = y1 - 0.5 * (z2 * y0 - z0 * y2)
        d2 = y2 - 0.5 * (z0 * y1 - z1 * y0)
        o0 = w_ie[0] + we0
        o1 = w_ie[1] + we1
        o2 = w_ie[2] + we2
        cor0 = o1 * v[2] - o2 * v[1]
        cor1 = o2 * v[0] - o0 * v[2]
        cor2 = o0 * v[1] - o1 * v[0]
        vo0, vo1, vo2 = v[0], v[1], v[2]
        v[0] += d0 + (g_n[0] - cor0) * dt
        v[1] += d1 + (g_n[1] - cor1) * dt
        v[2] += d2 + (g_n[2] - cor2) * dt
        pos[0] += 0.5 * (vo0 + v[0]) * dt
        pos[1] += 0.5 * (vo1 + v[1]) * dt
        pos[2] += 0.5 * (vo2 + v[2]) * dt
        # attitude
        _rv_quat(al0, al1, al2, qa)
        _qmul(q, qa, qt)
        _rv_quat(-z0, -z1, -z2, qb)
        _qmul(qb, qt, q)
        nq = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
        for i in range(4):
            q[i] /= nq
        quat_to_dcm(q, c1)
        lever = T - (j + 0.5) * dt
        wgt = lever * dt
        for r in range(3):
            for c in range(3):
                cm[r, c] = 0.5 * (c0[r, c] + c1[r, c])
                s0[r, c] += cm[r, c] * dt
                s1[r, c] += cm[r, c] * wgt
                c0[r, c] = c1[r, c]
        for i in range(3):
            for jj in range(3):
                wj = a0 if jj == 0 else (a1 if jj == 1 else a2)
                fj = u0 if jj == 0 else (u1 if jj == 1 else u2)
                for r in range(3):
                    x = cm[r, i] * wj
                    gg[0, i, jj, r] += x
                    gg[1, i, jj, r] += x * lever
                    y = cm[r, i] * fj
                    ga[0, i, jj, r] += y
                    ga[1, i, jj, r] += y * lever


@numba.njit(cache=True)
def correct_attitude(q, phi):
    """Feed back an estimated attitude error in place: mat_ns <- exp([phi x]) mat_ns_c,
    i.e. q <- q(phi) * q."""
    qa = np.empty(4)
    qt = np.empty(4)
    _rv_quat(phi[0], phi[1], phi[2], qa)
    _qmul(qa, q, qt)
    nq = math.sqrt(qt[0] * qt[0] + qt[1] * qt[1] + qt[2] * qt[2] + qt[3] * qt[3])
    for i in range(4):
        q[i] = qt[i] / nq
