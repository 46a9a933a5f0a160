"""Motion of a moored, swaying ship: a :class:`rins_cal.motion.BaseMotion` given as data.

The vehicle (gimbal base b, right-forward-up) swings about its mean attitude
``mat_nb0`` (the scenario's ``vehicle_heading`` unless the motion file gives one):

    mat_nb(t) = mat_nb0 @ Rz(-yaw(t)) Rx(pitch(t)) Ry(roll(t))

(the heading / pitch / roll convention of :mod:`alignment.attitude`: yaw clockwise
from north, pitch bow up, roll right side down), and its motion centre is displaced
from the mooring point by ``pos_n = Rz(-heading0) (sway, surge, heave)`` (sway along
the mean right axis, surge along the mean forward axis, heave up). Each of the six
channels is a sum of sinusoids ``sum a_i sin(w_i t + p_i)``: components given one by
one, and a random sea state — a seeded, stationary process made of ``components``
sinusoids whose amplitudes follow a JONSWAP spectrum (Pierson-Moskowitz for
``gamma = 1``) of the given peak period, with random frequencies inside equal bins
and random phases, scaled to the given RMS. Every derivative is therefore exact:
``w_nb_b`` from the Euler-angle rates, ``vel_n`` and ``acc_n`` by differentiating the
sinusoids (checked by finite differences in ``tests/test_moored.py``).

The IMU sits at ``lever_b`` (m, in b) from the motion centre. The mooring keeps the
mean position within ``radius`` (m) of the mooring point: the sum of the surge and
sway amplitudes (the largest excursion the sums of sinusoids can reach) and the
lever arm's horizontal swing must fit inside it.

The motion file (TOML), units at the edge through :mod:`rins_cal.units`::

    seed = 7                             # the sea-state draws (optional, default 0)
    lever_arm = ["0 m", "2 m", "4 m"]    # IMU from the motion centre, in b
    [mooring]
    radius = "5 m"
    [mean]                               # optional; default: the scenario's heading
    heading = "30 deg"
    [roll]
    sinusoids = [{amplitude = "5 deg", period = "8 s", phase = "0 deg"}]
    [pitch]
    sea = {rms = "1 deg", peak_period = "7 s", gamma = 3.3, components = 32}
    [heave]
    sinusoids = [{amplitude = "0.5 m", period = "6 s"}]

Channels: ``roll``, ``pitch``, ``yaw`` (angles), ``heave``, ``surge``, ``sway``
(lengths); each optional, with ``sinusoids`` and/or ``sea``. :func:`load_motion`
reads and checks the file (unknown keys, wrong units, negative amplitudes or
periods, a lever arm without unit, a zero mooring radius: an
:class:`rins_cal.config.InputError` naming the file, the key and the fix).
:meth:`MooredMotion.to_dict` gives the SI description written into a dataset's
metadata (``meta["motion"]``) and :func:`motion_from_dict` reads it back.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from . import units
from .config import InputError, Table, find_file_or_preset, load_toml
from .motion import BaseState
from .sensors import run_rng

__all__ = ["Waves", "MooredMotion", "load_motion", "motion_from_dict", "motion_from_meta", "jonswap",
           "ANGLE_CHANNELS", "LENGTH_CHANNELS", "MOTION_STREAM"]

ANGLE_CHANNELS = ("roll", "pitch", "yaw")
LENGTH_CHANNELS = ("heave", "surge", "sway")
#: random stream of the sea-state draws (one per channel: MOTION_STREAM + channel index)
MOTION_STREAM = 300
_CHUNK = 1 << 15


# ------------------------------------------------------------------ one channel

@dataclass
class Waves:
    """A sum of sinusoids ``sum a_i sin(w_i t + p_i)``: amplitudes ``amp`` (SI), angular
    frequencies ``omega`` (rad/s), phases ``phase`` (rad)."""

    amp: np.ndarray = field(default_factory=lambda: np.zeros(0))
    omega: np.ndarray = field(default_factory=lambda: np.zeros(0))
    phase: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def __post_init__(self):
        self.amp = np.asarray(self.amp, dtype=float).ravel()
        self.omega = np.asarray(self.omega, dtype=float).ravel()
        self.phase = np.asarray(self.phase, dtype=float).ravel()

    def __add__(self, other: "Waves") -> "Waves":
        return Waves(np.concatenate([self.amp, other.amp]), np.concatenate([self.omega, other.omega]),
                     np.concatenate([self.phase, other.phase]))

    @property
    def bound(self) -> float:
        """The largest value the sum can reach: the sum of the amplitudes."""
        return float(np.abs(self.amp).sum())

    @property
    def rms(self) -> float:
        return float(math.sqrt(0.5 * (self.amp ** 2).sum()))

    def __call__(self, t: np.ndarray, order: int = 2) -> np.ndarray:
        """Value and derivatives up to ``order`` at times ``t`` (n,): ``(order + 1, n)``."""
        t = np.asarray(t, dtype=float)
        out = np.zeros((order + 1,) + t.shape)
        if len(self.amp) == 0:
            return out
        for c0 in range(0, t.size, _CHUNK):
            tc = t.ravel()[c0:c0 + _CHUNK]
            arg = np.multiply.outer(tc, self.omega) + self.phase
            s = np.sin(arg)
            c = np.cos(arg) if order >= 1 else None
            sl = np.s_[c0:c0 + len(tc)]
            aw = self.amp
            for k in range(order + 1):
                # d^k/dt^k a sin(w t + p) = a w^k sin(w t + p + k pi/2)
                base = s if k % 2 == 0 else c
                sign = 1.0 if k % 4 < 2 else -1.0
                out.reshape(order + 1, -1)[k, sl] = sign * (base @ aw)
                aw = aw * self.omega
        return out

    def to_dict(self) -> dict:
        return {"amp": self.amp.tolist(), "omega": self.omega.tolist(), "phase": self.phase.tolist()}


def jonswap(omega, peak_period: float, gamma: float = 3.3) -> np.ndarray:
    """JONSWAP spectral shape (unnormalised) at angular frequencies ``omega`` (rad/s):
    ``w^-5 exp(-5/4 (wp/w)^4) gamma^r``, ``r = exp(-(w - wp)^2 / (2 s^2 wp^2))``,
    s = 0.07 below the peak and 0.09 above; gamma = 1 is Pierson-Moskowitz."""
    w = np.asarray(omega, dtype=float)
    wp = 2.0 * math.pi / peak_period
    s = np.where(w <= wp, 0.07, 0.09)
    r = np.exp(-((w - wp) ** 2) / (2.0 * s ** 2 * wp ** 2))
    return w ** -5 * np.exp(-1.25 * (wp / w) ** 4) * gamma ** r


def sea_state(rms: float, peak_period: float, gamma: float, components: int, rng: np.random.Generator) -> Waves:
    """A random sea-state channel of the given RMS: ``components`` sinusoids from
    0.6 to 3 times the peak frequency, one per equal bin at a random frequency inside
    it, amplitude sqrt(2 S(w) dw) (then scaled to the RMS), uniform random phase."""
    wp = 2.0 * math.pi / peak_period
    edges = np.linspace(0.6 * wp, 3.0 * wp, components + 1)
    omega = edges[:-1] + rng.random(components) * np.diff(edges)
    amp = np.sqrt(2.0 * jonswap(omega, peak_period, gamma) * np.diff(edges))
    amp *= rms / math.sqrt(0.5 * (amp ** 2).sum())
    phase = rng.random(components) * 2.0 * math.pi
    return Waves(amp, omega, phase)


# ------------------------------------------------------------------ the motion

def _rz(h):
    c, s = np.cos(h), np.sin(h)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, s, z], -1), np.stack([-s, c, z], -1), np.stack([z, z, o], -1)], -2)


def _rx(p):
    c, s = np.cos(p), np.sin(p)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([o, z, z], -1), np.stack([z, c, -s], -1), np.stack([z, s, c], -1)], -2)


def _ry(r):
    c, s = np.cos(r), np.sin(r)
    z, o = np.zeros_like(c), np.ones_like(c)
    return np.stack([np.stack([c, z, s], -1), np.stack([z, o, z], -1), np.stack([-s, z, c], -1)], -2)


def _tmv(m, v):
    """m^T v for stacks (n, 3, 3), (n, 3)."""
    return np.einsum("nji,nj->ni", m, v)


@dataclass
class MooredMotion:
    """A moored ship's motion (see the module docstring). ``channels`` maps each of
    :data:`ANGLE_CHANNELS` (rad) and :data:`LENGTH_CHANNELS` (m) to its :class:`Waves`;
    ``mat_nb0`` the mean attitude (None: the scenario's); ``lever_b`` (3,) m;
    ``radius`` the mooring radius, m."""

    channels: dict
    lever_b: np.ndarray = field(default_factory=lambda: np.zeros(3))
    radius: float = 10.0
    mat_nb0: np.ndarray | None = None
    source: str = ""

    def __post_init__(self):
        self.lever_b = np.asarray(self.lever_b, dtype=float).reshape(3)
        for name in ANGLE_CHANNELS + LENGTH_CHANNELS:
            self.channels.setdefault(name, Waves())

    def with_mean(self, mat_nb0) -> "MooredMotion":
        """The same motion about the mean attitude ``mat_nb0`` if it has none of its own."""
        if self.mat_nb0 is not None:
            return self
        return MooredMotion(dict(self.channels), self.lever_b.copy(), self.radius,
                            np.asarray(mat_nb0, dtype=float), self.source)

    @property
    def mean(self) -> np.ndarray:
        return np.eye(3) if self.mat_nb0 is None else np.asarray(self.mat_nb0, dtype=float)

    @property
    def is_static(self) -> bool:
        return all(len(w.amp) == 0 or not np.any(w.amp) for w in self.channels.values())

    def _heading_mat(self) -> np.ndarray:
        c = self.mean
        return _rz(np.array(math.atan2(c[0, 1], c[1, 1])))

    def angles(self, t, order: int = 2) -> np.ndarray:
        """(yaw, pitch, roll) and their derivatives, ``(order + 1, n, 3)``."""
        return np.stack([self.channels[c](t, order) for c in ("yaw", "pitch", "roll")], -1)

    def attitude(self, t) -> np.ndarray:
        """``mat_nb`` at times ``t``, ``(n, 3, 3)``: :meth:`state`'s attitude alone (the same
        numbers, without the rates and displacements a caller of one attitude would pay for)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ang = self.angles(t, 0)
        return self.mean @ (_rz(ang[0, :, 0]) @ _rx(ang[0, :, 1]) @ _ry(ang[0, :, 2]))

    def state(self, t) -> BaseState:
        """Attitude, body rate, and the motion centre's displacement, velocity and
        acceleration at times ``t`` (exact derivatives)."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ang = self.angles(t, 2)
        rz, rx, ry = _rz(ang[0, :, 0]), _rx(ang[0, :, 1]), _ry(ang[0, :, 2])
        mat_nb = self.mean @ (rz @ rx @ ry)
        w, dw = self._body_rate(ang, rx, ry, 1)
        d = np.stack([self.channels[c](t, 2) for c in ("sway", "surge", "heave")], -1)   # (3, n, 3)
        mh = self._heading_mat()
        pos, vel, acc = (d[k] @ mh.T for k in range(3))
        return BaseState(t, mat_nb, w, pos, vel, acc, dw)

    @staticmethod
    def _body_rate(ang, rx, ry, order: int = 0):
        """w_nb_b of Rz(-yaw) Rx(pitch) Ry(roll) and (order 1) its derivative:
        w = Ry^T (Rx^T e3 (-yaw') + e1 pitch') + e2 roll'."""
        n = ang.shape[1]
        e1 = np.zeros((n, 3))
        e1[:, 0] = 1.0
        e2 = np.zeros((n, 3))
        e2[:, 1] = 1.0
        e3 = np.zeros((n, 3))
        e3[:, 2] = 1.0
        yd, pd, rd = ang[1, :, 0], ang[1, :, 1], ang[1, :, 2]
        a = _tmv(rx, e3) * (-yd)[:, None]
        b = a + e1 * pd[:, None]
        w = _tmv(ry, b) + e2 * rd[:, None]
        if order == 0:
            return (w,)
        ydd, pdd, rdd = ang[2, :, 0], ang[2, :, 1], ang[2, :, 2]
        ad = _tmv(rx, e3) * (-ydd)[:, None] - np.cross(e1 * pd[:, None], a)
        bd = ad + e1 * pdd[:, None]
        ryb = _tmv(ry, b)
        wd = _tmv(ry, bd) - np.cross(e2 * rd[:, None], ryb) + e2 * rdd[:, None]
        return w, wd

    def imu_track(self, t):
        """The IMU point: attitude ``mat_nb`` (n, 3, 3), body rate ``w_nb_b`` and its
        derivative ``dw_nb_b`` (n, 3), and its displacement, velocity and acceleration
        from the mooring point (n, 3), lever arm included:
        ``p + mat_nb l``, ``v + mat_nb (w x l)``, ``a + mat_nb (w' x l + w x (w x l))``."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        ang = self.angles(t, 2)
        rz, rx, ry = _rz(ang[0, :, 0]), _rx(ang[0, :, 1]), _ry(ang[0, :, 2])
        mat_nb = self.mean @ (rz @ rx @ ry)
        w, wd = self._body_rate(ang, rx, ry, 1)
        d = np.stack([self.channels[c](t, 2) for c in ("sway", "surge", "heave")], -1)
        mh = self._heading_mat()
        pos, vel, acc = (d[k] @ mh.T for k in range(3))
        lev = np.broadcast_to(self.lever_b, w.shape)
        wl = np.cross(w, lev)
        pos = pos + mat_nb @ self.lever_b
        vel = vel + np.einsum("nij,nj->ni", mat_nb, wl)
        acc = acc + np.einsum("nij,nj->ni", mat_nb, np.cross(wd, lev) + np.cross(w, wl))
        return {"mat_nb": mat_nb, "w_nb_b": w, "dw_nb_b": wd, "pos_n": pos, "vel_n": vel, "acc_n": acc}

    def imu_position(self, t):
        """The IMU point's displacement from the mooring point and its velocity, (n, 3)
        each, n frame: the same as :meth:`imu_track`'s ``pos_n`` and ``vel_n`` (to
        round-off) without the attitude matrices. The lever arm is turned vector by
        vector, ``l -> Ry(roll) l -> Rx(pitch) . -> Rz(-yaw) . -> mat_nb0 .``, carrying
        the derivative of each step (``d/dt R(a, theta) u = R u' + theta' a x (R u)``):
        a few dozen operations on (n,) arrays, the navigator's reference track."""
        t = np.atleast_1d(np.asarray(t, dtype=float))
        yaw, pitch, roll = (self.channels[c](t, 1) for c in ("yaw", "pitch", "roll"))
        lx, ly, lz = (np.full(t.shape, float(x)) for x in self.lever_b)
        dx = np.zeros(t.shape)
        dy = np.zeros(t.shape)
        dz = np.zeros(t.shape)
        # Ry(roll): x' = c x + s z, z' = -s x + c z; derivative + roll' e2 x u
        c, s = np.cos(roll[0]), np.sin(roll[0])
        x1, z1 = c * lx + s * lz, -s * lx + c * lz
        dx1, dz1 = c * dx + s * dz + roll[1] * z1, -s * dx + c * dz - roll[1] * x1
        y1, dy1 = ly, dy
        # Rx(pitch): y' = c y - s z, z' = s y + c z; + pitch' e1 x u = (0, -z, y) pitch'
        c, s = np.cos(pitch[0]), np.sin(pitch[0])
        y2, z2 = c * y1 - s * z1, s * y1 + c * z1
        dy2, dz2 = c * dy1 - s * dz1 - pitch[1] * z2, s * dy1 + c * dz1 + pitch[1] * y2
        x2, dx2 = x1, dx1
        # Rz(-yaw): x' = c x + s y, y' = -s x + c y; + yaw' (-e3) x u = (y, -x, 0) yaw'
        c, s = np.cos(yaw[0]), np.sin(yaw[0])
        x3, y3 = c * x2 + s * y2, -s * x2 + c * y2
        dx3, dy3 = c * dx2 + s * dy2 + yaw[1] * y3, -s * dx2 + c * dy2 - yaw[1] * x3
        u = np.stack([x3, y3, z2], -1)
        du = np.stack([dx3, dy3, dz2], -1)
        m0 = self.mean
        d = np.stack([self.channels[k](t, 1) for k in ("sway", "surge", "heave")], -1)     # (2, n, 3)
        mh = self._heading_mat()
        return d[0] @ mh.T + u @ m0.T, d[1] @ mh.T + du @ m0.T

    def horizontal_reach(self) -> float:
        """Largest horizontal distance of the IMU from the mooring point the motion can
        reach (a bound): surge and sway amplitudes plus the lever arm's length."""
        return math.hypot(self.channels["surge"].bound, self.channels["sway"].bound) + \
            float(np.linalg.norm(self.lever_b[:2]))

    def to_dict(self) -> dict:
        """SI description (``meta["motion"]`` of a dataset)."""
        return {"kind": "moored", "units": "SI (rad, m, rad/s)", "lever_b": self.lever_b.tolist(),
                "radius": self.radius, "mat_nb0": None if self.mat_nb0 is None else np.asarray(self.mat_nb0).tolist(),
                "channels": {k: w.to_dict() for k, w in self.channels.items() if len(w.amp)},
                "source": self.source}


def motion_from_dict(d: dict, source=None) -> MooredMotion:
    """Inverse of :meth:`MooredMotion.to_dict`."""
    try:
        if d.get("kind") != "moored":
            raise ValueError(f"unknown motion kind {d.get('kind')!r}")
        ch = {k: Waves(v["amp"], v["omega"], v["phase"]) for k, v in d.get("channels", {}).items()}
        unknown = set(ch) - set(ANGLE_CHANNELS + LENGTH_CHANNELS)
        if unknown:
            raise ValueError(f"unknown channel {sorted(unknown)[0]!r}")
        m0 = d.get("mat_nb0")
        return MooredMotion(ch, np.asarray(d["lever_b"], float), float(d["radius"]),
                            None if m0 is None else np.asarray(m0, float).reshape(3, 3), str(d.get("source", "")))
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"malformed motion description ({exc})", source=source, key="meta.motion",
                         fix="regenerate the dataset with rins-cal simulate --motion FILE") from None


def motion_from_meta(meta: dict, source=None) -> MooredMotion | None:
    """The motion written in a dataset's metadata, or None for a static base."""
    d = (meta or {}).get("motion")
    return None if not d else motion_from_dict(d, source)


# ------------------------------------------------------------------ the file

def _channel(tab: Table, name: str, dim: str, rng: np.random.Generator) -> Waves:
    unit_ex = "5 deg" if dim == "angle" else "0.5 m"
    waves = Waves()
    sins = tab.raw("sinusoids", [])
    if not isinstance(sins, list):
        raise tab.error("sinusoids", "expected a list of tables {amplitude, period, phase}",
                        fix=f"write sinusoids = [{{amplitude = \"{unit_ex}\", period = \"8 s\"}}]")
    amp, om, ph = [], [], []
    for i, s in enumerate(sins):
        st = Table(s, tab.source, tab._key(f"sinusoids[{i}]"))
        amp.append(st.quantity("amplitude", dim, nonnegative=True))
        om.append(2.0 * math.pi / st.quantity("period", "time", positive=True))
        ph.append(st.quantity("phase", "angle", 0.0))
        st.check_unknown()
    waves = waves + Waves(amp, om, ph)
    if tab.has("sea"):
        sea = tab.table("sea")
        rms = sea.quantity("rms", dim, nonnegative=True)
        tp = sea.quantity("peak_period", "time", positive=True)
        gamma = sea.raw("gamma", 3.3)
        if isinstance(gamma, bool) or not isinstance(gamma, (int, float)) or not 1.0 <= gamma <= 10.0:
            raise sea.error("gamma", f"the JONSWAP peak enhancement must be a number from 1 to 10, got {gamma!r}",
                            fix="use 3.3 (JONSWAP mean) or 1 (Pierson-Moskowitz)")
        n = sea.integer("components", 32, minimum=1)
        sea.check_unknown()
        waves = waves + sea_state(rms, tp, float(gamma), n, rng)
    tab.check_unknown()
    return waves


def load_motion(path) -> MooredMotion:
    """Read and check a motion file (see the module docstring), or a shipped preset by
    name (``moored-5deg-8s``, ``sea-state-4``)."""
    path = find_file_or_preset(path, "rins_cal.presets.motions", "motion")
    top = Table(load_toml(path), path)
    seed = top.integer("seed", 0, minimum=0)
    lever = top.raw("lever_arm", ["0 m", "0 m", "0 m"])
    if not isinstance(lever, list) or len(lever) != 3:
        raise top.error("lever_arm", f"expected three lengths (x right, y forward, z up in b), got {lever!r}",
                        fix='write lever_arm = ["0 m", "2 m", "4 m"]')
    lever_b = []
    for i, v in enumerate(lever):
        try:
            lever_b.append(units.parse_quantity(v, "length"))
        except ValueError as exc:
            raise top.error("lever_arm", f"component {i}: {exc}", fix='write lever_arm = ["0 m", "2 m", "4 m"]') \
                from None
    moor = top.table("mooring", {})
    radius = moor.quantity("radius", "length", 10.0)
    if not radius > 0:
        raise moor.error("radius", f"the mooring radius must be positive, got {moor.data.get('radius')!r}",
                         fix="give the radius of the circle the mooring keeps the ship in, e.g. radius = \"5 m\"")
    moor.check_unknown()
    mat_nb0 = None
    if top.has("mean"):
        mean = top.table("mean")
        h = mean.quantity("heading", "angle", 0.0)
        p = mean.quantity("pitch", "angle", 0.0)
        r = mean.quantity("roll", "angle", 0.0)
        mean.check_unknown()
        mat_nb0 = _rz(np.array(h)) @ _rx(np.array(p)) @ _ry(np.array(r))
    channels = {}
    for k, name in enumerate(ANGLE_CHANNELS + LENGTH_CHANNELS):
        dim = "angle" if name in ANGLE_CHANNELS else "length"
        rng = run_rng(seed, 0, MOTION_STREAM + k)
        channels[name] = _channel(top.table(name), name, dim, rng) if top.has(name) else Waves()
    top.check_unknown()
    for name in ANGLE_CHANNELS:
        if channels[name].bound > math.radians(30.0):
            raise top.error(name, f"the {name} can reach {math.degrees(channels[name].bound):.3g} deg: a moored "
                            "ship's sway is a few degrees (the model is meant for |angle| < 30 deg)",
                            fix="give smaller amplitudes")
    motion = MooredMotion(channels, np.array(lever_b), radius, mat_nb0, str(path))
    reach = motion.horizontal_reach()
    if reach > radius:
        raise top.error("mooring", f"surge, sway and the lever arm can take the IMU {reach:.3g} m from the mooring "
                        f"point, beyond the mooring radius {radius:g} m",
                        fix="give a larger radius or smaller surge / sway amplitudes")
    return motion
