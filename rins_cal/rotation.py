"""Small rotation helpers: skew matrices, axis rotations, rotation vectors, quaternions.

Conventions: ``mat_ab`` projects frame-b vectors into frame a. A quaternion is
``(w, x, y, z)`` scalar first, ``q_ab`` the same rotation as ``mat_ab``. A rotation
vector ``rv`` of frame b relative to a gives ``mat_ab = exp([rv x])``. Functions take
one sample ``(3,)`` / ``(3, 3)`` or a stack ``(n, 3)`` / ``(n, 3, 3)``.
"""
from __future__ import annotations

import numpy as np

__all__ = ["skew", "axis_rotation", "rotvec_to_mat", "mat_to_rotvec", "mat_to_quat", "quat_to_mat",
           "AXES"]

#: named axes of the navigation frame (ENU) as unit vectors
AXES = {"E": np.array([1.0, 0.0, 0.0]), "N": np.array([0.0, 1.0, 0.0]), "U": np.array([0.0, 0.0, 1.0])}


def skew(v):
    """Cross-product matrix ``[v x]`` of ``(3,)`` or ``(n, 3)``."""
    v = np.asarray(v, dtype=float)
    if v.shape == (3,):                    # one vector (a filter's every step): one array built
        x, y, z = v.tolist()
        return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    out = np.zeros(v.shape[:-1] + (3, 3))
    out[..., 0, 1] = -v[..., 2]
    out[..., 0, 2] = v[..., 1]
    out[..., 1, 0] = v[..., 2]
    out[..., 1, 2] = -v[..., 0]
    out[..., 2, 0] = -v[..., 1]
    out[..., 2, 1] = v[..., 0]
    return out


def axis_rotation(axis, angle):
    """Rotation matrix turning by ``angle`` (rad, scalar or ``(n,)``) about unit ``axis`` (3,),
    right-handed (Rodrigues): R = I cos + [a x] sin + a a^T (1 - cos)."""
    axis = np.asarray(axis, dtype=float)
    angle = np.asarray(angle, dtype=float)
    c = np.cos(angle)[..., None, None]
    s = np.sin(angle)[..., None, None]
    return np.eye(3) * c + skew(axis) * s + np.outer(axis, axis) * (1.0 - c)


def rotvec_to_mat(rv):
    """exp([rv x]) for ``(3,)`` or ``(n, 3)``, accurate for small angles."""
    rv = np.asarray(rv, dtype=float)
    th2 = np.sum(rv * rv, axis=-1)
    th = np.sqrt(th2)
    small = th < 1e-4
    safe = np.where(small, 1.0, th)
    a = np.where(small, 1.0 - th2 / 6.0 + th2 ** 2 / 120.0, np.sin(safe) / safe)
    b = np.where(small, 0.5 - th2 / 24.0 + th2 ** 2 / 720.0, (1.0 - np.cos(safe)) / safe ** 2)
    k = skew(rv)
    return np.eye(3) + a[..., None, None] * k + b[..., None, None] * (k @ k)


def mat_to_rotvec(mat):
    """Inverse of :func:`rotvec_to_mat` (angles below pi)."""
    mat = np.asarray(mat, dtype=float)
    return _quat_to_rotvec(mat_to_quat(mat))


def _quat_to_rotvec(q):
    w = np.clip(q[..., 0], -1.0, 1.0)
    v = q[..., 1:]
    sign = np.where(w < 0, -1.0, 1.0)[..., None]
    w = np.abs(w)
    v = v * sign
    s = np.linalg.norm(v, axis=-1)
    ang = 2.0 * np.arctan2(s, w)
    small = s < 1e-8
    fac = np.where(small, 2.0 / np.where(w == 0, 1.0, w), ang / np.where(small, 1.0, s))
    return v * fac[..., None]


def mat_to_quat(mat):
    """Unit quaternion (w, x, y, z), w >= 0, of a rotation matrix (Shepperd's method)."""
    m = np.asarray(mat, dtype=float)
    flat = m.reshape(-1, 3, 3)
    q = np.empty((flat.shape[0], 4))
    tr = np.trace(flat, axis1=1, axis2=2)
    cand = np.stack([tr, flat[:, 0, 0], flat[:, 1, 1], flat[:, 2, 2]], axis=1)
    best = np.argmax(cand, axis=1)
    for i, r in enumerate(flat):
        k = best[i]
        if k == 0:
            s = np.sqrt(1.0 + tr[i]) * 2.0
            q[i] = [0.25 * s, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s, (r[1, 0] - r[0, 1]) / s]
        elif k == 1:
            s = np.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2]) * 2.0
            q[i] = [(r[2, 1] - r[1, 2]) / s, 0.25 * s, (r[0, 1] + r[1, 0]) / s, (r[0, 2] + r[2, 0]) / s]
        elif k == 2:
            s = np.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2]) * 2.0
            q[i] = [(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, 0.25 * s, (r[1, 2] + r[2, 1]) / s]
        else:
            s = np.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1]) * 2.0
            q[i] = [(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s, (r[1, 2] + r[2, 1]) / s, 0.25 * s]
    q *= np.where(q[:, :1] < 0, -1.0, 1.0)
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return q.reshape(m.shape[:-2] + (4,))


def quat_to_mat(q):
    """Rotation matrix of a unit quaternion (w, x, y, z), ``(4,)`` or ``(n, 4)``."""
    q = np.asarray(q, dtype=float)
    w, x, y, z = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    out = np.empty(q.shape[:-1] + (3, 3))
    out[..., 0, 0] = 1 - 2 * (y * y + z * z)
    out[..., 0, 1] = 2 * (x * y - w * z)
    out[..., 0, 2] = 2 * (x * z + w * y)
    out[..., 1, 0] = 2 * (x * y + w * z)
    out[..., 1, 1] = 1 - 2 * (x * x + z * z)
    out[..., 1, 2] = 2 * (y * z - w * x)
    out[..., 2, 0] = 2 * (x * z - w * y)
    out[..., 2, 1] = 2 * (y * z + w * x)
    out[..., 2, 2] = 1 - 2 * (x * x + y * y)
    return out
