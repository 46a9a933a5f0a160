"""Free-inertial strapdown navigation on the IMU increments of a dataset (static case).

The mechanization (ENU navigation frame n, WGS-84 Earth of :mod:`rins_cal.earth`) runs
one *update* per pair of IMU samples ("two-subsample" algorithm, update interval
``T = 2 dt``). With the subsample increments ``dth1, dth2`` (rad) and ``dv1, dv2``
(m/s) in the IMU frame s:

* attitude, s frame: ``phi = alpha + 2/3 dth1 x dth2`` with ``alpha = dth1 + dth2``
  (coning correction, exact for a linearly varying rate), turned into the exact
  quaternion exponential ``q(phi) = (cos |phi|/2, sin(|phi|/2) phi/|phi|)`` (a
  truncated series below 0.05 rad that is exact to round-off);
* attitude, n frame: the computed frame turns by ``zeta = (w_ie + w_en) T`` with the
  rates at the mid-point of the update (position and velocity extrapolated), so
  ``q_ns <- q(zeta)* q_ns q(phi) = q_ns [q(mat_sn zeta)* q(phi)]``, renormalised (the two
  small rotations are combined first: in a stop they cancel and leave ``q_ns`` untouched
  by round-off, which would otherwise accumulate, the same each update);
* velocity: ``dv_s = u + 1/2 alpha x u + (1/6 + |alpha|^2/320) alpha x (alpha x u)
  + 2/3 (dth1 x dv2 + dv1 x dth2) + ag (ag . (zs x u))/12 - |ag|^2 (zs x u)/24`` with
  ``u = dv1 + dv2``, ``zs = mat_sn zeta``, ``ag = alpha - zs`` (rotation compensation and
  sculling; the second- and fourth-order coefficients make a constant-rate turn of the
  IMU under a specific force fixed in space exact to ``O(|alpha|^5)``, the last two terms
  remove the fourth-order cross term of that turn with the Earth rate), projected with
  the attitude at the start of the update and taken to the mid-update navigation frame
  by ``I - 1/2 [zeta x] + 1/12 [zeta x]^2`` (exact to third order for a specific force
  that is constant in n); then Coriolis ``-(2 w_ie + w_en) x v`` and Somigliana normal
  gravity at the mid-point;
* position: latitude and longitude by the trapezoidal rule on the north and east
  velocity over the meridian and prime-vertical radii.

**Vertical channel: held.** ``v_U = 0`` after every update and the height stays at
its known value (the site height). This is the choice of the linear error engine
(:mod:`rins_cal.linear`) too; free-inertial vertical channels diverge and a static
RINS has a known height.

Why pairs of samples: the two-subsample corrections use only the two samples of the
update, while a one-sample-per-update "previous sample" correction
(``dth_k + 1/12 dth_(k-1) x dth_k``) mixes the samples on both sides of the instant a
gimbal turn starts or stops. There the rate jumps by the 6 deg/s of the turn and the
previous-sample terms produce a spurious ``1/12 dt^2 f x w_gimbal`` (about 8e-6 m/s at
100 Hz) in the velocity at every turn start and stop. The schemes' segment boundaries
fall on even sample counts (30 s at any integer rate), so no update straddles one.

Every step is exact to round-off for the simulator's motion (a static vehicle, a
constant-rate gimbal turn, the Earth rate): with error-free sensors the position error
stays at round-off level for the whole run (see ``tests/test_navigate.py``). State and
sums are double precision; latitude and longitude are carried as offsets from the start
position so that the small increments are not rounded against the full angle.

Results are decimated at ``output_step`` (default 1 s): time, latitude, longitude,
velocity, attitude, the north/east position error against the true static site (m),
the attitude error phi against the dataset's true ``q_ns`` (SPEC phi-angle convention:
``mat_ns_c = (I - [phi x]) mat_ns``, here extracted exactly as
``mat_ns_c mat_ns^T = exp(-[phi x])``) and the TRMS over the run, integrated at every
update (not from the decimated history).

:func:`navigate` runs the compiled kernel (numba, in chunks, with a progress callback);
:func:`navigate_reference` the same step written plainly with numpy in a Python loop
(some two thousand times slower: for checks and the benchmark).
The derivations and the validation figures are in ``docs/navigation.md``.
"""
from __future__ import annotations

import math
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field, replace

import numpy as np

from .jit import numba
from . import earth, units
from .rotation import _quat_to_rotvec, mat_to_quat, quat_to_mat, rotvec_to_mat
from .imudata import ImuData       # not .simulate: reading and navigating a dataset need no simulator
from .dataset import iter_chunks

__all__ = ["NavState", "NavResult", "initial_state", "navigate", "navigate_reference", "trms_over_runs",
           "default_output_step",
           "quat_mul", "attitude_error", "ALGORITHM"]

#: short description stored with every result
ALGORITHM = ("two-subsample strapdown (coning 2/3 dth1 x dth2, rotation + sculling), ENU, WGS-84, "
             "vertical channel held")

# earth constants used by the kernel
_A = earth.A
_E2 = earth.E2
_W = earth.RATE


@dataclass
class NavState:
    """A navigation state: where the run starts (or ended).

    ``lat``, ``lon`` rad; ``alt`` m (held); ``vel_n`` (3,) ENU m/s (``v_U`` is held at 0);
    ``q_ns`` (4,) attitude of the IMU, scalar first; ``time`` s from the start of the
    dataset (a run from a later time starts at that sample).
    """

    lat: float
    lon: float
    alt: float
    vel_n: np.ndarray = field(default_factory=lambda: np.zeros(3))
    q_ns: np.ndarray = field(default_factory=lambda: np.array([1.0, 0.0, 0.0, 0.0]))
    time: float = 0.0

    @property
    def mat_ns(self) -> np.ndarray:
        return quat_to_mat(np.asarray(self.q_ns, dtype=float))


@dataclass
class NavResult:
    """History of a navigation run, decimated at ``output_step``.

    Arrays have one row per output time (the start included): ``time`` (n,) s,
    ``lat``/``lon`` (n,) rad, ``vel_n`` (n, 3) m/s ENU, ``q_ns`` (n, 4),
    ``pos_err`` (n, 2) north and east position error against the true site, m,
    ``att_err`` (n, 3) phi-angle attitude error (E, N, U), rad (NaN without truth).
    ``trms`` m, the SPEC TRMS sqrt(mean over time of dN^2 + dE^2), integrated at every
    update (trapezoidal rule); ``mean_square`` its square (the Monte Carlo currency);
    ``final`` the state at the end of the run; ``final_pos_err`` (2,) and
    ``final_att_err`` (3,) the errors there.
    """

    time: np.ndarray
    lat: np.ndarray
    lon: np.ndarray
    vel_n: np.ndarray
    q_ns: np.ndarray
    pos_err: np.ndarray
    att_err: np.ndarray
    trms: float
    final: NavState
    final_pos_err: np.ndarray
    final_att_err: np.ndarray
    rate_hz: float
    output_step: float
    site: tuple
    algorithm: str = ALGORITHM
    diagnostics: dict = field(default_factory=dict)

    @property
    def north(self) -> np.ndarray:
        return self.pos_err[:, 0]

    @property
    def east(self) -> np.ndarray:
        return self.pos_err[:, 1]

    @property
    def mean_square(self) -> float:
        return self.trms ** 2

    @property
    def trms_nm(self) -> float:
        return self.trms / units.NM

    @property
    def duration(self) -> float:
        return float(self.final.time - self.time[0])


# ------------------------------------------------------------------ quaternions

def quat_mul(p, q):
    """Hamilton product p q of quaternions (w, x, y, z), ``(4,)`` or ``(n, 4)``;
    ``mat(p q) = mat(p) @ mat(q)``."""
    p = np.asarray(p, dtype=float)
    q = np.asarray(q, dtype=float)
    pw, px, py, pz = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    qw, qx, qy, qz = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([pw * qw - px * qx - py * qy - pz * qz,
                     pw * qx + px * qw + py * qz - pz * qy,
                     pw * qy - px * qz + py * qw + pz * qx,
                     pw * qz + px * qy - py * qx + pz * qw], axis=-1)


def _conj(q):
    q = np.array(q, dtype=float)
    q[..., 1:] *= -1.0
    return q


def attitude_error(q_ns_c, q_ns_true):
    """phi-angle error (E, N, U) of computed attitudes against the truth, rad:
    ``mat_ns_c mat_ns_true^T = exp(-[phi x])`` (= ``I - [phi x]`` to first order).
    ``(4,)`` or ``(n, 4)`` in, ``(3,)`` or ``(n, 3)`` out."""
    return -_quat_to_rotvec(quat_mul(q_ns_c, _conj(q_ns_true)))


# ------------------------------------------------------------------ set-up

def _site(data: ImuData):
    s = data.meta.get("site")
    if not s:
        raise ValueError("the dataset has no site (meta['site']): cannot navigate")
    return float(s["lat"]), float(s["lon"]), float(s["alt"])


def _truth(data: ImuData):
    return data.meta.get("truth") or None


def initial_state(data: ImuData, init_att=None) -> NavState:
    """The start of a free-inertial run on a simulated dataset: the true site, zero
    velocity, and the true attitude ``q_ns0`` with the initial attitude error applied,
    ``mat_ns_c = exp(-[phi x]) mat_ns`` (the SPEC ``(I - [phi x]) mat_ns`` made exactly
    orthogonal). ``phi`` is the truth's ``errors.init_att`` unless ``init_att`` is given."""
    truth = _truth(data)
    if truth is None or "q_ns0" not in truth:
        raise ValueError("the dataset carries no truth (meta['truth']['q_ns0']): give the initial "
                         "state as a NavState (e.g. from an alignment)")
    lat, lon, alt = _site(data)
    if init_att is None:
        init_att = truth.get("errors", {}).get("init_att", [0.0, 0.0, 0.0])
    phi = np.asarray(init_att, dtype=float)
    mat = rotvec_to_mat(-phi) @ quat_to_mat(np.asarray(truth["q_ns0"], dtype=float))
    vel = np.zeros(3)
    from .moored import motion_from_meta

    motion = motion_from_meta(data.meta)
    if motion is not None:          # a moving base: the IMU's true position and velocity at t = 0
        from .moving_truth import kinematics

        kin = kinematics(motion, earth.Site(lat, lon, alt), np.array([0.0]))
        lat, lon, vel = float(kin["lat"][0]), float(kin["lon"][0]), kin["v_n"][0].copy()
        vel[2] = 0.0
    return NavState(lat, lon, alt, vel, mat_to_quat(mat), 0.0)


def default_output_step(rate_hz: float) -> float:
    """1 s when that is a whole number of updates (two samples), else 2 s, else the whole
    number of updates nearest to 1 s."""
    for step in (1.0, 2.0):
        every = step * rate_hz / 2.0
        if abs(every - round(every)) < 1e-9 and round(every) >= 1:
            return step
    return max(1, round(rate_hz / 2.0)) * 2.0 / rate_hz


def _prepare(data: ImuData, init: NavState | None, output_step: float | None):
    if output_step is None:
        output_step = default_output_step(float(data.rate_hz))
    if init is None:
        init = initial_state(data)
    rate = float(data.rate_hz)
    k0 = init.time * rate
    if abs(k0 - round(k0)) > 1e-6 or k0 < 0:
        raise ValueError(f"the initial state's time {init.time} s is not on a sample of the {rate:g} Hz data")
    k0 = int(round(k0))
    n = data.n - k0
    if n < 2:
        raise ValueError(f"nothing to navigate: the dataset has {data.n} samples and the run starts at sample {k0}")
    every = output_step * rate / 2.0
    if not output_step > 0 or abs(every - round(every)) > 1e-6 or round(every) < 1:
        raise ValueError(f"output step {output_step} s is not a whole number of updates; at {rate:g} Hz "
                         f"an update is 2 samples ({2.0 / rate:g} s): use a multiple of that")
    every = int(round(every))
    q0 = np.asarray(init.q_ns, dtype=float)
    q0 = q0 / np.linalg.norm(q0)
    site = _site(data)
    return init, k0, n, every, q0, site, output_step


def _finish(data, init, k0, n, every, site, t, dlat, dlon, vel, quat, pos_err, trms_sum, last, output_step,
            diagnostics) -> NavResult:
    """Assemble the result: absolute lat/lon, attitude errors against the truth."""
    rate = float(data.rate_hz)
    lat = init.lat + dlat
    lon = init.lon + dlon
    truth = _truth(data)
    if truth is not None and "q_ns0" in truth and data.q_ns is not None:
        idx = np.rint(t * rate).astype(np.int64) - 1
        q_true = np.empty((len(t), 4))
        q_true[idx >= 0] = data.q_ns[idx[idx >= 0]]
        if (idx < 0).any():
            q_true[idx < 0] = np.asarray(truth["q_ns0"], dtype=float)
        att = attitude_error(quat, q_true)
        q_end_true = data.q_ns[k0 + n - 1]
        final_att = attitude_error(last["q"], q_end_true)
    else:
        att = np.full((len(t), 3), np.nan)
        final_att = np.full(3, np.nan)
    final = NavState(init.lat + last["dlat"], init.lon + last["dlon"], init.alt, last["vel"], last["q"],
                     (k0 + n) / rate)
    return NavResult(t, lat, lon, vel, quat, pos_err, att, math.sqrt(max(trms_sum, 0.0) / (n / rate)),
                     final, last["pos_err"], final_att, rate, output_step, site, ALGORITHM, diagnostics)


def _error_scales(site):
    """metres per radian of latitude and longitude at the true site."""
    rn, re = earth.principal_radii(site[0], site[2])
    return float(rn), float(re) * math.cos(site[0])


# ------------------------------------------------------------------ compiled kernel

# reciprocals of the series constants (the kernel multiplies)
_C2_3 = 2.0 / 3.0
_C6, _C12, _C24, _C48, _C120, _C320, _C384 = (1.0 / x for x in (6.0, 12.0, 24.0, 48.0, 120.0, 320.0, 384.0))
_C720, _C3840, _C5040, _C40320, _C46080 = (1.0 / x for x in (720.0, 3840.0, 5040.0, 40320.0, 46080.0))
_C362880, _C645120 = 1.0 / 362880.0, 1.0 / 645120.0

# state vector of the kernel (carried between chunks)
_Q0, _Q1, _Q2, _Q3, _VE, _VN, _VEP, _VNP, _DLAT, _DLON, _R2, _ACC, _ROW = range(13)


@numba.njit(cache=True, inline="always")
def _qexp_parts(a2):
    """(cos(a/2), sin(a/2)/a) for a rotation angle a with a^2 = ``a2``: the quaternion of a
    rotation vector v is (c, s v). A series below a = 0.05 rad (next term < 4e-18)."""
    if a2 < 2.5e-3:
        return (1.0 + a2 * (-0.125 + a2 * (_C384 - a2 * _C46080)),
                0.5 + a2 * (-_C48 + a2 * (_C3840 - a2 * _C645120)))
    a = math.sqrt(a2)
    return math.cos(0.5 * a), math.sin(0.5 * a) / a


@numba.njit(cache=True, nogil=True)
def _nav_kernel(dth, dv, n_smp, h, st, lat0, alt, irm0, lat_off, lon_off, sc_n, sc_e, every, upd0, s0,
                out_t, out_dlat, out_dlon, out_v, out_q, out_pe, t0, moving, ref, rstride):
    """Navigate samples 0 .. n_smp-1 of ``dth``/``dv`` (updates of two samples; an odd
    last sample makes a one-sample update). ``st`` carries the state between calls;
    ``upd0`` and ``s0`` count the updates and samples done before this call.
    ``irm0`` is 1 / the meridian radius at the start, used only to extrapolate the
    mid-update latitude (its change over a run moves that by far less than round-off).
    sin and cos of the latitude come from those of the start latitude and a series in
    the offset (exact to round-off below 0.01 rad); divisions by constants are products
    with their reciprocals.

    Moving base (``moving`` > 0): ``ref[:, j]`` (4, n_smp) is the IMU's true latitude and
    longitude offsets from the site, height and vertical velocity at the end of sample
    j; the position error is taken against the true track; with ``moving`` = 2 the
    vertical channel follows the reference (height in the radii, v_U in the Coriolis
    term) instead of being held. ``rstride`` = 2 (``moving`` = 1 only, with an even
    ``n_smp``): ``ref`` holds the update ends alone, ``ref[:, i]`` at the end of sample 2 i + 1."""
    q0 = st[0]
    q1 = st[1]
    q2 = st[2]
    q3 = st[3]
    ve = st[4]
    vn = st[5]
    vep = st[6]
    vnp = st[7]
    dlat = st[8]
    dlon = st[9]
    r2 = st[10]
    acc = st[11]
    row = int(st[12])
    one_e2 = 1.0 - _E2
    s_lat0 = math.sin(lat0)
    c_lat0 = math.cos(lat0)
    upd = upd0
    k = 0
    while k < n_smp:
        jm = k
        a1x = dth[k, 0]
        a1y = dth[k, 1]
        a1z = dth[k, 2]
        v1x = dv[k, 0]
        v1y = dv[k, 1]
        v1z = dv[k, 2]
        if k + 1 < n_smp:
            a2x = dth[k + 1, 0]
            a2y = dth[k + 1, 1]
            a2z = dth[k + 1, 2]
            v2x = dv[k + 1, 0]
            v2y = dv[k + 1, 1]
            v2z = dv[k + 1, 2]
            tt = 2.0 * h
            k += 2
        else:
            a2x = 0.0
            a2y = 0.0
            a2z = 0.0
            v2x = 0.0
            v2y = 0.0
            v2z = 0.0
            tt = h
            k += 1
        # ---- mid-update navigation quantities (extrapolated velocity and latitude)
        vem = ve + 0.5 * (ve - vep)
        vnm = vn + 0.5 * (vn - vnp)
        dm = dlat + 0.5 * tt * vnm * irm0              # mid-update latitude - lat0
        if abs(dm) < 0.01:
            d2 = dm * dm
            cd = 1.0 + d2 * (-0.5 + d2 * (_C24 + d2 * (-_C720 + d2 * _C40320)))
            sd = dm * (1.0 + d2 * (-_C6 + d2 * (_C120 + d2 * (-_C5040 + d2 * _C362880))))
            sl = s_lat0 * cd + c_lat0 * sd
            cl = c_lat0 * cd - s_lat0 * sd
        else:
            sl = math.sin(lat0 + dm)
            cl = math.cos(lat0 + dm)
        if moving == 2:
            altm = ref[2, jm]
            vum = ref[3, jm]
        else:
            altm = alt
            vum = 0.0
        iw = 1.0 / (1.0 - _E2 * sl * sl)
        rn_ = _A * math.sqrt(iw)
        rm = rn_ * one_e2 * iw + altm
        re = rn_ + altm
        irm = 1.0 / rm
        ire = 1.0 / re
        icl = 1.0 / cl
        wie_n = _W * cl
        wie_u = _W * sl
        wen_e = -vnm * irm
        wen_n = vem * ire
        wen_u = vem * sl * icl * ire
        zx = wen_e * tt
        zy = (wie_n + wen_n) * tt
        zz = (wie_u + wen_u) * tt
        # ---- body increments: coning, rotation compensation, sculling
        alx = a1x + a2x
        aly = a1y + a2y
        alz = a1z + a2z
        cx = a1y * a2z - a1z * a2y
        cy = a1z * a2x - a1x * a2z
        cz = a1x * a2y - a1y * a2x
        px = alx + _C2_3 * cx
        py = aly + _C2_3 * cy
        pz = alz + _C2_3 * cz
        ux = v1x + v2x
        uy = v1y + v2y
        uz = v1z + v2z
        th2 = alx * alx + aly * aly + alz * alz
        # alpha x u and alpha x (alpha x u)
        bx = aly * uz - alz * uy
        by = alz * ux - alx * uz
        bz = alx * uy - aly * ux
        ex = aly * bz - alz * by
        ey = alz * bx - alx * bz
        ez = alx * by - aly * bx
        c2 = _C6 + th2 * _C320
        # sculling 2/3 (dth1 x dv2 + dv1 x dth2)
        sx = (a1y * v2z - a1z * v2y) + (v1y * a2z - v1z * a2y)
        sy = (a1z * v2x - a1x * v2z) + (v1z * a2x - v1x * a2z)
        sz = (a1x * v2y - a1y * v2x) + (v1x * a2y - v1y * a2x)
        # fourth-order term of the navigation-frame rate against the turn:
        # zs = zeta seen in s (mat_sn zeta), ag = alpha - zs the turn relative to n,
        # ag (ag . (zs x u)) / 12 - |ag|^2 (zs x u) / 24
        tx = -2.0 * (q2 * zz - q3 * zy)
        ty = -2.0 * (q3 * zx - q1 * zz)
        tz = -2.0 * (q1 * zy - q2 * zx)
        zsx = zx + q0 * tx - (q2 * tz - q3 * ty)
        zsy = zy + q0 * ty - (q3 * tx - q1 * tz)
        zsz = zz + q0 * tz - (q1 * ty - q2 * tx)
        agx = alx - zsx
        agy = aly - zsy
        agz = alz - zsz
        yx = zsy * uz - zsz * uy
        yy = zsz * ux - zsx * uz
        yz = zsx * uy - zsy * ux
        k1 = (agx * yx + agy * yy + agz * yz) * _C12
        k2 = (agx * agx + agy * agy + agz * agz) * _C24
        dsx = ux + 0.5 * bx + c2 * ex + _C2_3 * sx + (k1 * agx - k2 * yx)
        dsy = uy + 0.5 * by + c2 * ey + _C2_3 * sy + (k1 * agy - k2 * yy)
        dsz = uz + 0.5 * bz + c2 * ez + _C2_3 * sz + (k1 * agz - k2 * yz)
        # ---- project with q_ns: x' = x + 2 q0 (r x x) + 2 r x (r x x), r = (q1, q2, q3)
        tx = 2.0 * (q2 * dsz - q3 * dsy)
        ty = 2.0 * (q3 * dsx - q1 * dsz)
        tz = 2.0 * (q1 * dsy - q2 * dsx)
        dnx = dsx + q0 * tx + (q2 * tz - q3 * ty)
        dny = dsy + q0 * ty + (q3 * tx - q1 * tz)
        dnz = dsz + q0 * tz + (q1 * ty - q2 * tx)
        # to the mid-update n frame: (I - [z x]/2 + [z x]^2/12) dn
        gx = zy * dnz - zz * dny
        gy = zz * dnx - zx * dnz
        gz = zx * dny - zy * dnx
        hx = zy * gz - zz * gy
        hy = zz * gx - zx * gz
        dnx = dnx - 0.5 * gx + hx * _C12
        dny = dny - 0.5 * gy + hy * _C12
        # Coriolis (2 w_ie + w_en) x v, v_U = 0 when held (else the reference's); gravity acts on
        # the vertical channel only
        om_u = 2.0 * wie_u + wen_u
        ve_new = ve + dnx + om_u * vnm * tt
        vn_new = vn + dny - om_u * vem * tt
        if moving == 2:
            ve_new -= (2.0 * wie_n + wen_n) * vum * tt
            vn_new += wen_e * vum * tt
        # ---- attitude: q <- q(zeta)* q q(phi) = q [q(zs)* q(phi)], zs = mat_sn zeta: the two
        # small rotations are combined first, so that in a stop, where they cancel, q is
        # not touched by round-off
        pc, ps = _qexp_parts(px * px + py * py + pz * pz)
        zc, zs = _qexp_parts(zsx * zsx + zsy * zsy + zsz * zsz)
        bq1 = ps * px
        bq2 = ps * py
        bq3 = ps * pz
        nq1 = zs * zsx
        nq2 = zs * zsy
        nq3 = zs * zsz
        # r = (zc, -n) (pc, b) = (zc pc + n.b, zc b - pc n - n x b)
        r0 = zc * pc + (nq1 * bq1 + nq2 * bq2 + nq3 * bq3)
        r1 = (zc * bq1 - pc * nq1) - (nq2 * bq3 - nq3 * bq2)
        r2_ = (zc * bq2 - pc * nq2) - (nq3 * bq1 - nq1 * bq3)
        r3 = (zc * bq3 - pc * nq3) - (nq1 * bq2 - nq2 * bq1)
        a0 = q0 * r0 - q1 * r1 - q2 * r2_ - q3 * r3
        a1 = q0 * r1 + q1 * r0 + q2 * r3 - q3 * r2_
        a2 = q0 * r2_ - q1 * r3 + q2 * r0 + q3 * r1
        a3 = q0 * r3 + q1 * r2_ - q2 * r1 + q3 * r0
        q0 = a0
        q1 = a1
        q2 = a2
        q3 = a3
        nrm = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        q0 *= nrm
        q1 *= nrm
        q2 *= nrm
        q3 *= nrm
        # ---- position (trapezoidal), the vertical channel held
        dlat += 0.5 * tt * (vn + vn_new) * irm
        dlon += 0.5 * tt * (ve + ve_new) * ire * icl
        vep = ve
        vnp = vn
        ve = ve_new
        vn = vn_new
        en = (dlat + lat_off) * sc_n
        ee = (dlon + lon_off) * sc_e
        if moving > 0:
            je = (k - 1) // rstride
            en -= ref[0, je] * sc_n
            ee -= ref[1, je] * sc_e
        r2n = en * en + ee * ee
        acc += 0.5 * tt * (r2 + r2n)
        r2 = r2n
        upd += 1
        if upd % every == 0:
            out_t[row] = t0 + (s0 + k) * h
            out_dlat[row] = dlat
            out_dlon[row] = dlon
            out_v[row, 0] = ve
            out_v[row, 1] = vn
            out_v[row, 2] = 0.0
            out_q[row, 0] = q0
            out_q[row, 1] = q1
            out_q[row, 2] = q2
            out_q[row, 3] = q3
            out_pe[row, 0] = en
            out_pe[row, 1] = ee
            row += 1
    st[0] = q0
    st[1] = q1
    st[2] = q2
    st[3] = q3
    st[4] = ve
    st[5] = vn
    st[6] = vep
    st[7] = vnp
    st[8] = dlat
    st[9] = dlon
    st[10] = r2
    st[11] = acc
    st[12] = row
    return upd


def _moving_reference(data: ImuData, site, vertical: str):
    """(mode, motion): the kernel's moving-base mode (0 static, 1 truth track, 2 truth
    track and vertical reference) and the dataset's motion (``meta["motion"]``)."""
    if vertical not in ("held", "reference"):
        raise ValueError(f"vertical must be 'held' or 'reference', got {vertical!r}")
    from .moored import motion_from_meta

    motion = motion_from_meta(data.meta)
    if motion is None or motion.is_static:
        if vertical == "reference" and motion is None:
            raise ValueError("a vertical reference needs the dataset's motion (meta['motion'])")
        return (0 if motion is None else (2 if vertical == "reference" else 1)), motion
    return (2 if vertical == "reference" else 1), motion


_TRACK_CHANNELS = ("yaw", "pitch", "roll", "sway", "surge", "heave")


#: samples of the track computed per block: the channel pass fills a block, the vector pass
#: turns it into the track (small enough to stay in the first-level cache)
_TRACK_BLOCK = 512

# sin x = x (1 - x^2/3! (1 - x^2/(4 5) (1 - ...))): the nested factors of the Taylor series to
# x^23; for |x| <= pi/2 the truncation is below 5e-21 relative (x^25 / 25!), under round-off
_SIN_TERMS = tuple(1.0 / ((2 * k) * (2 * k + 1)) for k in range(1, 12))


@numba.njit(cache=True, nogil=True, inline="always")
def _sin_small(x):
    """sin x for |x| <= pi/2 by the nested Taylor series (branch-free: it vectorises)."""
    z = x * x
    r = 1.0
    for k in range(10, -1, -1):
        r = 1.0 - z * _SIN_TERMS[k] * r
    return x * r


@numba.njit(cache=True, nogil=True)
def _track_kernel(t_first, h, n, amp, omega, phase, ptr, lever, m0, mh, inv_m, inv_n_cos, alt, out):
    """The reference track of :func:`_track` at ``t_first + j h``, j < n, compiled, into
    ``out`` (4, n): the lever arm turned as in :meth:`rins_cal.moored.MooredMotion.imu_position`
    (the cosines of the angles, below 90 deg by the motion file's checks, as sqrt(1 - sin^2)).

    By blocks of :data:`_TRACK_BLOCK` samples, three passes without recurrences across
    samples (loops the compiler vectorises): the channels, each sinusoid ``a sin(w t + p)``
    started exactly at the block's first sample (libm) and carried through the block by the
    angle-sum formulas with ``sin, cos(w i h)`` tabulated once a call (a few ulp); the
    angles' sines (the Taylor series of :func:`_sin_small` where every angle of the block is
    within pi/2, libm otherwise); the lever arm and the track."""
    nc = len(amp)
    B = min(_TRACK_BLOCK, max(n, 1))          # a short call (one sample) tabulates no more than it uses
    ct = np.empty((nc, B))
    st = np.empty((nc, B))
    for k in range(nc):
        for i in range(B):
            ct[k, i] = math.cos(omega[k] * (i * h))
            st[k, i] = math.sin(omega[k] * (i * h))
    val = np.empty((6, B))
    der = np.empty((6, B))
    sn = np.empty((3, B))
    lx, ly, lz = lever[0], lever[1], lever[2]
    # the matrices' elements as scalars: the loops then load nothing but the blocks
    g00, g01, g02, g10, g11, g12, g20, g21, g22 = (m0[0, 0], m0[0, 1], m0[0, 2], m0[1, 0], m0[1, 1], m0[1, 2],
                                                   m0[2, 0], m0[2, 1], m0[2, 2])
    h00, h01, h02, h10, h11, h12, h20, h21, h22 = (mh[0, 0], mh[0, 1], mh[0, 2], mh[1, 0], mh[1, 1], mh[1, 2],
                                                   mh[2, 0], mh[2, 1], mh[2, 2])
    for j0 in range(0, n, B):
        nb = min(B, n - j0)
        # ---- the channels
        for ch in range(6):
            for i in range(nb):
                val[ch, i] = 0.0
                der[ch, i] = 0.0
            for k in range(ptr[ch], ptr[ch + 1]):
                arg = omega[k] * (t_first + j0 * h) + phase[k]
                s0 = amp[k] * math.sin(arg)
                c0 = amp[k] * math.cos(arg)
                w = omega[k]
                for i in range(nb):
                    val[ch, i] += s0 * ct[k, i] + c0 * st[k, i]
                    der[ch, i] += w * (c0 * ct[k, i] - s0 * st[k, i])
        big = 0.0
        for ch in range(3):
            for i in range(nb):
                big = max(big, abs(val[ch, i]))
        # ---- the angles' sines
        if big <= 0.5 * math.pi:
            for ch in range(3):
                for j in range(nb):
                    sn[ch, j] = _sin_small(val[ch, j])
        else:
            for ch in range(3):
                for j in range(nb):
                    sn[ch, j] = math.sin(val[ch, j])
        # ---- Ry(roll), Rx(pitch), Rz(-yaw) with their derivatives, and the track
        for j in range(nb):
            sr = sn[2, j]
            cr = math.sqrt(1.0 - sr * sr)
            x1 = cr * lx + sr * lz
            z1 = -sr * lx + cr * lz
            dx1 = der[2, j] * z1
            dz1 = -der[2, j] * x1
            sp = sn[1, j]
            cp = math.sqrt(1.0 - sp * sp)
            y2 = cp * ly - sp * z1
            z2 = sp * ly + cp * z1
            dy2 = -sp * dz1 - der[1, j] * z2
            dz2 = cp * dz1 + der[1, j] * y2
            sy = sn[0, j]
            cy = math.sqrt(1.0 - sy * sy)
            x3 = cy * x1 + sy * y2
            y3 = -sy * x1 + cy * y2
            dx3 = cy * dx1 + sy * dy2 + der[0, j] * y3
            dy3 = -sy * dx1 + cy * dy2 - der[0, j] * x3
            v3 = val[3, j]
            v4 = val[4, j]
            v5 = val[5, j]
            pe = h00 * v3 + h01 * v4 + h02 * v5 + g00 * x3 + g01 * y3 + g02 * z2
            pn = h10 * v3 + h11 * v4 + h12 * v5 + g10 * x3 + g11 * y3 + g12 * z2
            pu = h20 * v3 + h21 * v4 + h22 * v5 + g20 * x3 + g21 * y3 + g22 * z2
            vu = h20 * der[3, j] + h21 * der[4, j] + h22 * der[5, j] + g20 * dx3 + g21 * dy3 + g22 * dz2
            out[0, j0 + j] = pn * inv_m
            out[1, j0 + j] = pe * inv_n_cos
            out[2, j0 + j] = alt + pu
            out[3, j0 + j] = vu


def _track_soa(motion, site, t_first: float, h: float, n: int) -> np.ndarray:
    """(4, n): :func:`_track`'s rows as the navigation kernel reads them."""
    ch = [motion.channels[k] for k in _TRACK_CHANNELS]
    ptr = np.concatenate([[0], np.cumsum([len(w.amp) for w in ch])]).astype(np.int64)
    amp, om, ph = (np.ascontiguousarray(np.concatenate([getattr(w, a) for w in ch] + [np.zeros(0)]))
                   for a in ("amp", "omega", "phase"))
    m0, n0 = (float(x) for x in earth.principal_radii(site[0], site[2]))
    out = np.empty((4, n))
    _track_kernel(float(t_first), float(h), int(n), amp, om, ph, ptr, np.ascontiguousarray(motion.lever_b, float),
                  np.ascontiguousarray(motion.mean, float), np.ascontiguousarray(motion._heading_mat(), float),
                  1.0 / m0, 1.0 / (n0 * math.cos(site[0])), float(site[2]), out)
    return out


def _track(motion, site, t_first: float, h: float, n: int) -> np.ndarray:
    """(n, 4): the IMU's true latitude and longitude offsets from the site (rad), height
    (m) and vertical velocity (m/s) at times ``t_first + j h``: the displacement over the
    radii at the mooring point (as :func:`rins_cal.moving_truth.reference_track`), that of
    :meth:`rins_cal.moored.MooredMotion.imu_position` (``tests/test_moored.py``: equal to
    1e-12 m), compiled."""
    return _track_soa(motion, site, t_first, h, n).T


def navigate(data: ImuData, init: NavState | None = None, *, output_step: float | None = None,
             chunk: int = 1 << 19, progress=None, vertical: str = "held") -> NavResult:
    """Free-inertial navigation over ``data`` (compiled kernel).

    ``init`` defaults to :func:`initial_state` (true site, zero velocity, true attitude
    with the dataset's initial attitude error). ``output_step`` (s) must be a whole
    number of updates (2 samples); by default 1 s (see :func:`default_output_step`). ``progress(done, total)`` is called after each chunk
    of ``chunk`` samples.

    A dataset with a base motion (``meta["motion"]``, :mod:`rins_cal.moored`) is
    navigated against the IMU's true track (the position error is computed minus it,
    every update); ``vertical="held"`` keeps v_U = 0 at the site height (a moored ship's
    mean sea level; the heave then enters the Coriolis term as an error),
    ``"reference"`` takes the height and v_U from the track (a perfect heave reference:
    the validation of the horizontal mechanisation, ``tests/test_moored.py``).
    """
    init, k0, n, every, q0, site, output_step = _prepare(data, init, output_step)
    mode, motion = _moving_reference(data, site, vertical)
    h = 1.0 / float(data.rate_hz)
    sc_n, sc_e = _error_scales(site)
    irm0 = 1.0 / float(earth.principal_radii(init.lat, init.alt)[0])
    lat_off = init.lat - site[0]
    lon_off = init.lon - site[1]
    n_upd = (n + 1) // 2
    n_out = n_upd // every + 1
    out_t = np.empty(n_out)
    out_dlat = np.empty(n_out)
    out_dlon = np.empty(n_out)
    out_v = np.empty((n_out, 3))
    out_q = np.empty((n_out, 4))
    out_pe = np.empty((n_out, 2))
    v0 = np.asarray(init.vel_n, dtype=float)
    t0 = k0 * h
    out_t[0] = t0
    out_dlat[0] = out_dlon[0] = 0.0
    out_v[0] = [v0[0], v0[1], 0.0]
    out_q[0] = q0
    out_pe[0] = [lat_off * sc_n, lon_off * sc_e]
    ref_end = np.zeros(4)
    if mode:
        ref_end = _track_soa(motion, site, t0, h, 1)[:, 0]
        out_pe[0] -= [ref_end[0] * sc_n, ref_end[1] * sc_e]
    r20 = float(out_pe[0] @ out_pe[0])
    st = np.array([q0[0], q0[1], q0[2], q0[3], v0[0], v0[1], v0[0], v0[1], 0.0, 0.0, r20, 0.0, 1.0])
    chunk = max(2, chunk - chunk % 2)
    if mode:
        chunk = min(chunk, 1 << 16)          # the reference track is computed chunk by chunk
    upd = 0
    ref = np.zeros((4, 1))

    def track(c0):
        # the track of the chunk at offset c0: at the update ends (held) or every sample
        m = min(chunk, n - c0)
        rstride = 2 if mode == 1 and m % 2 == 0 else 1
        return rstride, _track_soa(motion, site, t0 + (c0 + rstride) * h, rstride * h, m // rstride)

    # the next chunk's track is computed on a second thread while the kernel runs this
    # chunk (both release the GIL); the numbers do not depend on it
    pool = ThreadPoolExecutor(max_workers=1) if mode and n > chunk else None
    ahead = None
    for c0, (dth_c, dv_c) in iter_chunks(data, k0, k0 + n, chunk):   # CRC-checked when memory-mapped
        m = len(dth_c)
        rstride = 1
        if mode:
            rstride, ref = ahead.result() if ahead is not None else track(c0)
            ref_end = ref[:, -1]
            ahead = pool.submit(track, c0 + m) if pool is not None and c0 + m < n else None
        upd = _nav_kernel(dth_c, dv_c, m, h, st, init.lat, init.alt,
                          irm0, lat_off, lon_off, sc_n, sc_e, every, upd, c0, out_t, out_dlat, out_dlon, out_v, out_q,
                          out_pe, t0, mode, ref, rstride)
        if progress is not None:
            progress(c0 + m, n)
    if pool is not None:
        pool.shutdown()
    rows = int(st[_ROW])
    q_end = st[_Q0:_Q3 + 1].copy()
    last = {"dlat": st[_DLAT], "dlon": st[_DLON], "vel": np.array([st[_VE], st[_VN], 0.0]), "q": q_end,
            "pos_err": np.array([(st[_DLAT] + lat_off - ref_end[0]) * sc_n,
                                 (st[_DLON] + lon_off - ref_end[1]) * sc_e])}
    return _finish(data, init, k0, n, every, site, out_t[:rows], out_dlat[:rows], out_dlon[:rows],
                   out_v[:rows], out_q[:rows], out_pe[:rows], st[_ACC], last, output_step,
                   {"updates": upd, "samples": n, "start_sample": k0})


# ------------------------------------------------------------------ reference (plain numpy)

def _cross(a, b):
    """a x b of two (3,) vectors (``np.cross`` costs ten times more on single vectors)."""
    return np.array([a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]])


def _qexp(rv):
    """Quaternion of the rotation vector ``rv`` (3,), exact (series for small angles)."""
    c, s = _qexp_parts.py_func(float(rv @ rv))
    return np.concatenate([[c], s * rv])


def reference_step(q_ns, vel_n, vel_prev, lat, alt, rm0, dth1, dth2, dv1, dv2, tt):
    """One update of the mechanization, written plainly (numpy vectors). Returns
    ``(q_ns, vel_n, dlat, dlon)``: the new attitude and velocity and the latitude and
    longitude increments. ``vel_prev`` is the velocity at the start of the previous
    update (for the mid-point extrapolation), ``rm0`` the meridian radius used for
    extrapolating the mid-update latitude."""
    # mid-update navigation quantities
    v_mid = vel_n + 0.5 * (vel_n - vel_prev)
    v_mid[2] = 0.0
    lat_mid = lat + 0.5 * tt * v_mid[1] / rm0
    rm, re = earth.principal_radii(lat_mid, alt)
    w_ie = earth.earth_rate_n(lat_mid)
    w_en = np.array([-v_mid[1] / rm, v_mid[0] / re, v_mid[0] * math.sin(lat_mid) / (math.cos(lat_mid) * re)])
    zeta = (w_ie + w_en) * tt
    # body increments
    alpha = dth1 + dth2
    phi = alpha + 2.0 / 3.0 * _cross(dth1, dth2)
    u = dv1 + dv2
    c2 = 1.0 / 6.0 + (alpha @ alpha) / 320.0
    mat_ns = quat_to_mat(q_ns)
    zeta_s = mat_ns.T @ zeta
    a_g = alpha - zeta_s
    y = _cross(zeta_s, u)
    dv_s = (u + 0.5 * _cross(alpha, u) + c2 * _cross(alpha, _cross(alpha, u))
            + 2.0 / 3.0 * (_cross(dth1, dv2) + _cross(dv1, dth2))
            + (a_g * (a_g @ y) / 12.0 - (a_g @ a_g) * y / 24.0))
    dv_n = mat_ns @ dv_s
    dv_n = dv_n - 0.5 * _cross(zeta, dv_n) + _cross(zeta, _cross(zeta, dv_n)) / 12.0
    g_n = earth.gravity_n(lat_mid, alt)
    new_v = vel_n + dv_n + (g_n - _cross(2.0 * w_ie + w_en, v_mid)) * tt
    new_v[2] = 0.0                                      # vertical channel held
    # q(zeta)* q q(phi) = q [q(zeta_s)* q(phi)]: the small rotations combined first
    q = quat_mul(q_ns, quat_mul(_conj(_qexp(zeta_s)), _qexp(phi)))
    q = q / np.linalg.norm(q)
    dlat = 0.5 * tt * (vel_n[1] + new_v[1]) / rm
    dlon = 0.5 * tt * (vel_n[0] + new_v[0]) / (re * math.cos(lat_mid))
    return q, new_v, dlat, dlon


def navigate_reference(data: ImuData, init: NavState | None = None, *, output_step: float | None = None,
                       n_samples: int | None = None) -> NavResult:
    """The same mechanization as :func:`navigate`, one :func:`reference_step` per update in
    a Python loop (slow; for cross-checks and the benchmark). ``n_samples`` limits the run."""
    if n_samples is not None:
        data = replace(data, dtheta=data.dtheta[:n_samples], dv=data.dv[:n_samples], q_ns=data.q_ns[:n_samples],
                       label=data.label[:n_samples], turn=data.turn[:n_samples])
    init, k0, n, every, q, site, output_step = _prepare(data, init, output_step)
    h = 1.0 / float(data.rate_hz)
    sc_n, sc_e = _error_scales(site)
    rm0 = float(earth.principal_radii(init.lat, init.alt)[0])
    lat_off = init.lat - site[0]
    lon_off = init.lon - site[1]
    v = np.array([init.vel_n[0], init.vel_n[1], 0.0])
    v_prev = v.copy()
    dlat = dlon = 0.0
    pe = np.array([lat_off * sc_n, lon_off * sc_e])
    r2 = float(pe @ pe)
    acc = 0.0
    rows = {"t": [k0 * h], "dlat": [0.0], "dlon": [0.0], "v": [v.copy()], "q": [q.copy()], "pe": [pe]}
    zero = np.zeros(3)
    upd = 0
    k = k0
    end = k0 + n
    while k < end:
        if k + 1 < end:
            d1, d2, u1, u2, tt = data.dtheta[k], data.dtheta[k + 1], data.dv[k], data.dv[k + 1], 2.0 * h
            k += 2
        else:
            d1, d2, u1, u2, tt = data.dtheta[k], zero, data.dv[k], zero, h
            k += 1
        q, v_new, dla, dlo = reference_step(q, v, v_prev, init.lat + dlat, init.alt, rm0, d1, d2, u1, u2, tt)
        dlat += dla
        dlon += dlo
        v_prev, v = v, v_new
        pe = np.array([(dlat + lat_off) * sc_n, (dlon + lon_off) * sc_e])
        r2n = float(pe @ pe)
        acc += 0.5 * tt * (r2 + r2n)
        r2 = r2n
        upd += 1
        if upd % every == 0:
            for key, val in (("t", (k - k0) * h + k0 * h), ("dlat", dlat), ("dlon", dlon), ("v", v.copy()),
                             ("q", q.copy()), ("pe", pe)):
                rows[key].append(val)
    last = {"dlat": dlat, "dlon": dlon, "vel": v.copy(), "q": q.copy(), "pos_err": pe}
    return _finish(data, init, k0, n, every, site, np.array(rows["t"]), np.array(rows["dlat"]),
                   np.array(rows["dlon"]), np.array(rows["v"]), np.array(rows["q"]), np.array(rows["pe"]), acc,
                   last, output_step, {"updates": upd, "samples": n, "start_sample": k0})


def trms_over_runs(results) -> float:
    """Monte Carlo TRMS (SPEC): the root of the mean over runs of each run's mean square, m."""
    ms = [r.mean_square for r in results]
    if not ms:
        raise ValueError("no runs")
    return math.sqrt(sum(ms) / len(ms))
