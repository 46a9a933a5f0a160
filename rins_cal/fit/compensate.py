"""Apply a calibration to IMU data.

For each sample (IMU frame s) the calibrated errors are removed by inverting the sensor
model of :mod:`rins_cal.sensors`:

    dtheta_c = (I + K_g + A_g)^-1 (dtheta - b_g dt - G_th Int tau dt - S_m B_s dt)
    dv_c     = (I + K_a + A_a)^-1 (dv - b_a dt)

The thermal state is driven by the attitude history of the data (the gravity direction
``u_s = mat_sn (0, 0, -1)`` from ``q_ns``, which a RINS knows from its gimbal encoders and
navigation solution): ``tau' = (u_s - tau) / T_th``, integrated exactly per sample for
the mean gravity direction of the sample (the mid-point of its end attitudes), starting settled in the first attitude (the simulator's and the
calibration's convention: the unit has warmed up in its start attitude). The field is the
geomagnetic field at the data's site and date (IGRF), plus any coil field recorded in the
data's segment table. Terms the calibration did not estimate are left alone.
"""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from ..rotation import quat_to_mat
from ..imudata import ImuData
from .calibration import Calibration
from .estimate import site_vectors

__all__ = ["compensate"]

_KERNEL = []


def _kernel():
    """The compiled kernel, made on first use (numba, cache=True): importing this module (as
    ``rins_cal.fit`` does) costs no numba start-up, which ``rins-cal fit`` does not need."""
    if not _KERNEL:
        from ..jit import numba
        _KERNEL.append(numba.njit(cache=True)(_compensate_kernel_py))
    return _KERNEL[0]


def _compensate_kernel_py(dth, dv, mat_sn, down_n, field_n, coil_s, dt, bg, gth, sm, mg_inv, ba, ma_inv, tau_c,
                       out_th, out_dv):
    n = dth.shape[0]
    decay = math.exp(-dt / tau_c) if tau_c > 0 else 0.0
    tau = np.empty(3)
    u = np.empty(3)
    itau = np.empty(3)
    b = np.empty(3)
    r = np.empty(3)
    u_prev = np.empty(3)
    b_prev = np.empty(3)
    for c in range(3):
        tau[c] = mat_sn[0, c, 0] * down_n[0] + mat_sn[0, c, 1] * down_n[1] + mat_sn[0, c, 2] * down_n[2]
        u_prev[c] = tau[c]
        b_prev[c] = mat_sn[0, c, 0] * field_n[0] + mat_sn[0, c, 1] * field_n[1] + mat_sn[0, c, 2] * field_n[2]
    for k in range(n):
        for c in range(3):
            # the attitude is known at the interval ends: the mean over the interval is the
            # mid-point to second order in the turn angle per sample
            ue = mat_sn[k, c, 0] * down_n[0] + mat_sn[k, c, 1] * down_n[1] + mat_sn[k, c, 2] * down_n[2]
            be = mat_sn[k, c, 0] * field_n[0] + mat_sn[k, c, 1] * field_n[1] + mat_sn[k, c, 2] * field_n[2]
            u[c] = 0.5 * (ue + u_prev[c])
            b[c] = 0.5 * (be + b_prev[c]) + coil_s[k, c]
            u_prev[c] = ue
            b_prev[c] = be
            if tau_c > 0:
                itau[c] = u[c] * dt + (tau[c] - u[c]) * (1.0 - decay) * tau_c
                tau[c] = u[c] + (tau[c] - u[c]) * decay
            else:
                itau[c] = u[c] * dt
        for c in range(3):
            r[c] = (dth[k, c] - bg[c] * dt
                    - gth[c, 0] * itau[0] - gth[c, 1] * itau[1] - gth[c, 2] * itau[2]
                    - (sm[c, 0] * b[0] + sm[c, 1] * b[1] + sm[c, 2] * b[2]) * dt)
        for c in range(3):
            out_th[k, c] = mg_inv[c, 0] * r[0] + mg_inv[c, 1] * r[1] + mg_inv[c, 2] * r[2]
        for c in range(3):
            r[c] = dv[k, c] - ba[c] * dt
        for c in range(3):
            out_dv[k, c] = ma_inv[c, 0] * r[0] + ma_inv[c, 1] * r[1] + ma_inv[c, 2] * r[2]


def compensate(data: ImuData, calibration: Calibration) -> ImuData:
    """A copy of ``data`` with the calibrated errors removed (thermal state settled in the
    first sample's attitude)."""
    e = calibration.errors()
    mat_ns = quat_to_mat(data.q_ns)
    mat_sn = np.ascontiguousarray(np.transpose(mat_ns, (0, 2, 1)))
    site = site_vectors(data.meta)
    coil_s = np.zeros((data.n, 3))
    seg = data.meta.get("segments", {})
    if seg.get("field_b") is not None:
        field_b = np.asarray(seg["field_b"], dtype=float)
        if np.any(field_b != 0):
            t0 = np.asarray(seg["t0"], dtype=float)
            mid = (np.arange(data.n) + 0.5) * data.dt
            idx = np.clip(np.searchsorted(t0, mid, side="right") - 1, 0, len(t0) - 1)
            mat_nb = np.asarray(data.meta.get("truth", {}).get("mat_nb", data.meta.get("base_nominal", np.eye(3))))
            coil_n = field_b[idx] @ mat_nb.T
            coil_s = np.einsum("kij,kj->ki", mat_sn, coil_n)
    out_th = np.empty_like(data.dtheta)
    out_dv = np.empty_like(data.dv)
    _kernel()(np.ascontiguousarray(data.dtheta), np.ascontiguousarray(data.dv), mat_sn,
                       site.down_n, site.field_n, coil_s, data.dt, e.gyro_bias, e.thermal, e.magnetic,
                       np.linalg.inv(e.gyro_matrix), e.accel_bias, np.linalg.inv(e.accel_matrix),
                       e.thermal_tau, out_th, out_dv)
    meta = dict(data.meta)
    meta["compensated"] = {"calibration": calibration.record.get("dataset", {}),
                           "model": calibration.record.get("model"), "software": calibration.record.get("software")}
    return replace(data, dtheta=out_th, dv=out_dv, meta=meta)
