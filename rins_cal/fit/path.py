"""The attitude path of every turn, as the data show it: no rate profile assumed.

The segment table says where a turn starts and ends, about which base axis, and (through
the attitudes of the segments on either side) by which signed angle ``A``; it does not say
how the table got there (constant rate, trapezoidal ramps, jerk limits, a servo's
overshoot). The block model of :mod:`rins_cal.fit.model` integrates the Earth rate, gravity,
the fields and the thermal lag exactly over segments of *constant* rate, so each turn is
replaced here by a chain of constant-rate pieces that follows the measured angle:

1. the angle about the turn axis at every sample end inside the turn: from the **encoder**
   of the gimbal that turns, where the dataset has the channel (``segments.gimbal_axis``),
   else from the **gyro increments** projected on the turn axis (the axis is fixed in the
   IMU during a turn about a fixed base axis) less the Earth rate's component along it;
   dropped samples are filled with the mean rate of their neighbours;
2. scaled so that it reaches ``A`` exactly at the segment end (the scale factor error of
   the gyro, the encoder's offset and sign drop out: the stops are the attitudes the table
   gives) and starts at 0 at the segment start;
3. interpolated between the sample ends by a cubic Hermite curve (Catmull-Rom inside, the
   three-point one-sided slope at the two ends, :func:`_slopes`), evaluated at ``SUBDIVIDE``
   points per sample, and simplified (Douglas-Peucker) to the fewest vertices that stay
   within ``tolerance`` of it (a coasting phase becomes one piece, a ramp many).

What this costs the gyro turn blocks: a path read from the gyros themselves predicts the
along-axis sum of every block inside a turn from that block's own data, so only the whole
turn's angle is information; the consistency report takes one degree of freedom off the
gyro-turn expectation per block edge inside such a turn (unless the graph has states at the
block edges, quantisation remainders or wobble, whose leverage already holds it). A path read from the encoder is
independent of the gyros but carries the encoder's noise, which the gyro turn blocks get as
extra variance along the turn axis (the encoder's scatter in the stops).

The result is a :class:`~rins_cal.fit.stats.Segments` table whose turns are those pieces;
``parent`` maps each piece back to the segment it came from. The path is known to the
level of what it was read from (the gyros' noise summed, the encoder's noise, the
simplification's tolerance) and, between the sample ends, only as well as the slopes there
(a ramp that falls inside one sample has no shape in the data). Through gravity an angle
error about a horizontal axis moves the accelerometer sums: 1 arcsec over a 10 s block is
5e-4 m/s, as much as the noise of a 20 ug/sqrt(Hz) accelerometer over the block, so the
accelerometer turn blocks carry that error in their covariance
(:func:`rins_cal.fit.stats._path_accel_variance`, from the nodes' slope variances this
module returns and the gyro or encoder noise).
"""
from __future__ import annotations

import math

import numpy as np

from ..rotation import axis_rotation

__all__ = ["turn_angles", "turn_paths", "SUBDIVIDE"]

SUBDIVIDE = 4
#: base tolerance of the simplified path, rad (0.2 arcsec), plus the gyro quantum
PATH_TOLERANCE = 1e-6


def turn_angles(segs) -> np.ndarray:
    """Signed angle of every turn segment about its base axis (0 for stops): from the
    attitudes before and after it, the number of whole revolutions and the sign from the
    segment's rate and duration (a ramped turn lasts longer than ``A / rate``)."""
    out = np.zeros(len(segs))
    for i in np.flatnonzero(segs.kind == 1):
        guess = float(segs.rate[i] * segs.duration[i])
        if i + 1 >= len(segs):
            out[i] = guess
            continue
        a = segs.axis_b[i]
        R = segs.mat_bs0[i + 1] @ segs.mat_bs0[i].T
        c = np.clip((np.trace(R) - 1.0) / 2.0, -1.0, 1.0)
        s = 0.5 * float(a @ np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]))
        base = math.atan2(s, float(c))
        k = round((guess - base) / (2 * math.pi))
        cands = [base + 2 * math.pi * (k + j) for j in (-1, 0, 1)]
        out[i] = min(cands, key=lambda x: abs(x - guess) + (0.0 if x * guess > 0 else 1e-3))
    return out


def _slopes(t, y):
    """The slopes of the interpolating curve at the nodes (t, y), and the variance of their
    error. Inside: Catmull-Rom, the centred difference. At the two ends: the one-sided
    three-point difference (the slope at the end of the quadratic through the first three
    nodes), which is exact for a turn that starts at full rate and halves the error of the
    two-point one for a turn that ramps up inside the first sample (at 1 Hz a 6 deg/s^2
    ramp lasts one sample). Either way the data do not say how the rate changed within a
    sample: the slope at a node lies between the rates of the two intervals beside it
    (inside), or between the two-point rate and what the quadratic adds (at the ends); the
    error is taken as uniform over that range, its variance a third of the half-width
    squared. A constant-rate stretch has no width, a ramp's edges have."""
    n = len(t)
    if n < 3:
        return np.full(n, (y[-1] - y[0]) / max(t[-1] - t[0], 1e-300)), np.zeros(n)
    h = np.diff(t)
    r = np.diff(y) / h                              # the mean rate of each interval
    slopes = np.empty(n)
    half = np.empty(n)
    slopes[1:-1] = (y[2:] - y[:-2]) / (t[2:] - t[:-2])
    half[1:-1] = 0.5 * np.abs(r[1:] - r[:-1])
    c0 = h[0] * (r[1] - r[0]) / (h[0] + h[1])
    c1 = h[-1] * (r[-1] - r[-2]) / (h[-1] + h[-2])
    slopes[0], half[0] = r[0] - c0, abs(c0)
    slopes[-1], half[-1] = r[-1] + c1, abs(c1)
    return slopes, half ** 2 / 3.0


def _hermite(t, y, m, slopes=None):
    """The cubic Hermite curve through (t, y) with the slopes of :func:`_slopes`, at ``m``
    points per interval; returns the dense (t, y)."""
    if slopes is None:
        slopes = _slopes(t, y)[0]
    s = np.arange(m) / m
    h = np.diff(t)[:, None]
    h00 = 2 * s ** 3 - 3 * s ** 2 + 1
    h10 = s ** 3 - 2 * s ** 2 + s
    h01 = -2 * s ** 3 + 3 * s ** 2
    h11 = s ** 3 - s ** 2
    yy = (h00 * y[:-1, None] + h10 * h * slopes[:-1, None] + h01 * y[1:, None] + h11 * h * slopes[1:, None])
    tt = t[:-1, None] + h * s
    return np.append(tt.ravel(), t[-1]), np.append(yy.ravel(), y[-1])


def _simplify(t, y, tol) -> np.ndarray:
    """Indices of the Douglas-Peucker vertices of the polyline (t, y) within ``tol``."""
    keep = np.zeros(len(t), dtype=bool)
    keep[0] = keep[-1] = True
    stack = [(0, len(t) - 1)]
    while stack:
        a, b = stack.pop()
        if b - a < 2:
            continue
        line = y[a] + (y[b] - y[a]) * (t[a + 1:b] - t[a]) / (t[b] - t[a])
        dev = np.abs(y[a + 1:b] - line)
        j = int(np.argmax(dev))
        if dev[j] > tol:
            c = a + 1 + j
            keep[c] = True
            stack += [(a, c), (c, b)]
    return np.flatnonzero(keep)


def _measured_angle(segs, i, t_end, dt, dtheta, encoder, w_b, k_nom, t_start=None):
    """(sample-end times strictly inside the turn, cumulative angle there, total over the
    samples that touch the turn) for turn segment ``i``; ``t_start``: ``t_end - dt``, formed
    once by the caller."""
    ta, tb = segs.t0[i], segs.t0[i] + segs.duration[i]
    eps = 1e-6 * dt
    t_start = t_end - dt if t_start is None else t_start
    j0 = int(np.searchsorted(t_end, ta + eps, side="right"))        # first sample ending after ta
    j1 = int(np.searchsorted(t_start, tb - eps, side="left"))       # first sample starting at or after tb
    if j1 <= j0:
        return None
    a = segs.axis_b[i]
    gax = getattr(segs, "gimbal_axis", None)
    if encoder is not None and j0 > 0:
        enc = np.unwrap(np.asarray(encoder[j0 - 1:j1], dtype=float), axis=0)
        # the gimbal that turns: as the segment table says, else the channel that moved most
        ch = int(gax[i]) if gax is not None and gax[i] in (0, 1) else int(np.argmax(np.abs(enc[-1] - enc[0])))
        return t_end[j0:j1], enc[1:, ch] - enc[0, ch], "encoder"
    else:
        axis_s = segs.mat_bs0[i].T @ a
        inc = dtheta[j0:j1] @ axis_s - float(a @ w_b) * dt
        kn = np.arange(j0, j1) if k_nom is None else k_nom[j0:j1]       # None: contiguous samples
        if kn[-1] - kn[0] + 1 != len(kn):                    # dropped samples: fill with the neighbours' rate
            full = np.full(int(kn[-1] - kn[0] + 1), np.nan)
            full[kn - kn[0]] = inc
            bad = np.isnan(full)
            idx = np.arange(len(full))
            full[bad] = np.interp(idx[bad], idx[~bad], full[~bad])
            te = t_end[j0] + dt * idx
            inc = full
        else:
            te = t_end[j0:j1]
        return te, np.cumsum(inc), "gyro"


def turn_paths(segs, t_end: np.ndarray, dt: float, dtheta: np.ndarray, w_b: np.ndarray, *,
               encoder: np.ndarray | None = None, k_nominal: np.ndarray | None = None,
               tolerance: float = PATH_TOLERANCE, t_start: np.ndarray | None = None):
    """The segment table with every turn replaced by constant-rate pieces along its measured
    path (see the module docstring). ``t_end`` (n,) end time of each sample (nominal clock),
    ``w_b`` the Earth rate in the base frame; ``t_start``: ``t_end - dt`` where the caller has it.
    Returns (Segments, parent (m',), angles (m,),
    the source of each turn's path: "encoder", "gyro" or "constant rate", and per segment
    None or the path's nodes (t, angle, variance of the slope error there, :func:`_slopes`))."""
    from .stats import Segments
    angles = turn_angles(segs)
    cols = {k: [] for k in ("t0", "duration", "kind", "axis_b", "rate", "mat_bs0", "label", "field_b", "parent")}
    sources = [""] * len(segs)
    nodes = [None] * len(segs)

    def add(t0, d, kind, axis, rate, mat, label, fld, parent):
        for k, v in zip(cols, (t0, d, kind, axis, rate, mat, label, fld, parent)):
            cols[k].append(v)

    for i in range(len(segs)):
        d = float(segs.duration[i])
        if segs.kind[i] != 1 or d <= 0:
            add(segs.t0[i], d, segs.kind[i], segs.axis_b[i], segs.rate[i], segs.mat_bs0[i], segs.label[i],
                segs.field_b[i], i)
            continue
        ta, tb, A = float(segs.t0[i]), float(segs.t0[i] + d), float(angles[i])
        if t_start is None:
            t_start = t_end - dt
        meas = _measured_angle(segs, i, t_end, dt, dtheta, encoder, w_b, k_nominal, t_start)
        tt, yy = np.array([ta, tb]), np.array([0.0, A])
        sources[i] = "constant rate"
        if meas is not None:
            te, ang, src = meas
            total = ang[-1]
            inside = (te > ta + 1e-6 * dt) & (te < tb - 1e-6 * dt)
            if abs(total) > 0.5 * abs(A) and np.any(inside):
                tt = np.concatenate([[ta], te[inside], [tb]])
                yy = np.concatenate([[0.0], ang[inside] * (A / total), [A]])
                sources[i] = src
                m, v = _slopes(tt, yy)
                nodes[i] = (tt, yy, v)
                tt, yy = _hermite(tt, yy, SUBDIVIDE, m)
                keep = _simplify(tt, yy, tolerance)
                tt, yy = tt[keep], yy[keep]
        a = segs.axis_b[i]
        for j in range(len(tt) - 1):
            h = tt[j + 1] - tt[j]
            add(tt[j], h, 1, a, (yy[j + 1] - yy[j]) / h, axis_rotation(a, yy[j]) @ segs.mat_bs0[i], -1,
                np.zeros(3), i)
    out = Segments(np.array(cols["t0"], dtype=float), np.array(cols["duration"], dtype=float),
                   np.array(cols["kind"], dtype=np.int64), np.array(cols["axis_b"], dtype=float).reshape(-1, 3),
                   np.array(cols["rate"], dtype=float), np.array(cols["mat_bs0"], dtype=float).reshape(-1, 3, 3),
                   np.array(cols["label"], dtype=np.int64), np.array(cols["field_b"], dtype=float).reshape(-1, 3))
    return out, np.array(cols["parent"], dtype=np.int64), angles, sources, nodes
