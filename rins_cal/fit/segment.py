"""Segmentation from the data: find the stops and turns in the gyro signal and match them
to the procedure that was run.

A turn is where the angular rate, averaged over half a second (so that quantisation and
noise average out), exceeds ``threshold`` (default 1e-3 rad/s, 0.06 deg/s: 14 times the
Earth rate, far below any turntable's cruise rate), in the gyro signal or, where the log
has the gimbal encoders, in their angles. Times come from the time stamps where the log
has them (dropped samples do not shift them, and a dropped sample inside a turn counts
with the mean rotation of its neighbours). Nothing assumes a rate profile: the
turn's rotation is the sum of its angular increments (whatever the ramps), less the
Earth rate over its duration; its axis is mapped into the base frame through the IMU
attitude before the turn that the procedure gives.

Matching (in order; every mismatch is refused with an :class:`InputError` naming the turn):
the number of turns; each turn's axis within ``axis_tol`` (5 deg) of the procedure's base
axis; its signed angle within ``angle_tol`` (1 deg; plus the rotation filled in for samples
dropped inside the turn); each stop at least ``stop_fraction``
(90 %) of the procedure's stop duration; the detected times within ``time_tol`` of the
segment table's, when the dataset has one.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import InputError
from ..procedure import Procedure
from ..rotation import AXES

__all__ = ["Detected", "detect_turns", "match_procedure", "format_match"]


@dataclass
class Detected:
    start: float        # s
    end: float          # s
    rotation_s: np.ndarray   # (3,) rad, IMU frame
    missing: float = 0.0     # rad, rotation filled in for dropped samples (its uncertainty)


#: samples a screening pass handles at once (its buffers stay in the cache)
_SCREEN_SPAN = 1 << 16


def detect_turns(dtheta: np.ndarray, dt: float, *, threshold: float = 1e-3, window: float = 0.5,
                 merge_gap: float = 1.0, t_end: np.ndarray | None = None,
                 encoder: np.ndarray | None = None) -> list[Detected]:
    """Turns as runs of samples whose half-second mean rate exceeds ``threshold`` (rad/s).

    ``t_end`` (n,): the end time of each sample (the time stamps; default ``(k + 1) dt``), so
    that dropped samples do not shift the times. ``encoder`` (n, 2): the gimbal encoder angles
    where the log has them; a sample is then moving when either the gyro or an encoder says
    so (the encoder sees the table move without the gyro's noise and quantisation, the gyro
    sees a turn of an encoder that is not read out).

    The mean rate of sample ``k`` is that of the window ``[lo, hi)``, ``lo = k - w // 2``
    (clipped to the record), ``hi = lo + w`` (clipped), ``w`` samples of ``window`` seconds.
    It is evaluated exactly only where it can exceed the threshold: a screening pass bounds
    the window sum by the sums of ``|dtheta|`` (and of the encoder's ``|increments|``) over
    the two chunks of ``w`` samples that hold the window, and most of a calibration record
    (the stops) is cleared by the bound alone."""
    n = len(dtheta)
    if n == 0:
        return []
    w = max(1, int(round(window / dt)))
    enc = encoder if encoder is not None and len(encoder) == n else None

    def window_of(k):
        lo = np.clip(k - w // 2, 0, n)
        return lo, np.clip(lo + w, 0, n)

    cand = _screen(dtheta, enc, w, threshold * w * dt)
    runs = []                   # runs of moving samples; between candidate ranges nothing moves
    for j0, j1 in _runs(cand):
        k0 = 0 if j0 == 0 else j0 * w + w // 2                 # samples whose window starts in chunks j0 .. j1-1
        k1 = min(n, j1 * w + w // 2) if j1 < len(cand) else n
        if k1 <= k0:
            continue
        k = np.arange(k0, k1)
        lo, hi = window_of(k)
        a, b = int(lo[0]), int(hi[-1])
        cs = np.zeros((b - a + 1, 3))
        np.cumsum(dtheta[a:b], axis=0, out=cs[1:])
        rate = np.linalg.norm(cs[hi - a] - cs[lo - a], axis=1) / ((hi - lo) * dt)
        mv = rate > threshold
        if enc is not None:
            e0 = max(a - 1, 0)
            ue = np.unwrap(np.asarray(enc[e0:b], dtype=float), axis=0)
            # the angle at the start of sample i is that at the end of sample i - 1 (sample 0: its own)
            ce = lambda i: ue[np.maximum(i - 1, 0) - e0]        # noqa: E731
            erate = np.max(np.abs(ce(hi) - ce(lo)), axis=1) / ((hi - lo) * dt)
            mv |= erate > threshold
        runs += [(k0 + a, k0 + b) for a, b in _runs(mv)]
    if not runs:
        return []
    merged = [list(runs[0])]
    gap = int(round(merge_gap / dt))
    for a, b in runs[1:]:
        if a - merged[-1][1] <= gap:
            merged[-1][1] = b
        else:
            merged.append([a, b])
    t_at = (lambda k: (k + 1.0) * dt) if t_end is None else (lambda k: float(t_end[k]))
    out = []
    for a, b in merged:
        a0, b0 = max(0, int(a) - w), min(n, int(b) + w)
        rot = np.add.reduce(dtheta[a0:b0], axis=0)
        filled = 0.0
        if t_end is not None and b0 - a0 > 1:
            # dropped samples (gaps in the stamps): their rotation is the mean of their neighbours'
            te = np.asarray(t_end[a0:b0], dtype=float)
            miss = np.maximum(np.round(np.diff(te) / dt) - 1.0, 0.0)       # before samples a0+1 .. b0-1
            for k in np.flatnonzero(miss) + a0 + 1:
                fill = miss[k - a0 - 1] * 0.5 * (dtheta[k - 1] + dtheta[k])
                rot = rot + fill
                filled += float(np.linalg.norm(fill))
        out.append(Detected(float(t_at(a0) - dt), float(t_at(b0 - 1)), rot, filled))
    return out


def _screen(dtheta, enc, w: int, limit: float) -> np.ndarray:
    """Per chunk ``j`` of ``w`` samples: whether a window starting in it may have a mean rate
    above the threshold (``limit`` = threshold * w * dt). The bound is the norm of the sums of
    ``|dtheta|`` over chunks ``j`` and ``j + 1`` (the encoder: the largest channel's sum of
    ``|increment|``, which bounds its unwrapped change); the last two chunks, where windows
    are clipped, are always evaluated."""
    n = len(dtheta)
    nch = -(-n // w)
    bound = np.empty((nch, 3))
    ebound = np.zeros((nch, 2)) if enc is not None else None
    span = max(w, (_SCREEN_SPAN // w) * w)
    buf = np.empty((3, span))
    ebuf = np.empty((2, span)) if enc is not None else None
    for s0 in range(0, n, span):
        s1 = min(n, s0 + span)
        m = s1 - s0
        c0 = s0 // w
        nc = -(-m // w)
        blk = buf[:, :nc * w]
        np.abs(dtheta[s0:s1].T, out=blk[:, :m])
        blk[:, m:] = 0.0
        bound[c0:c0 + nc] = np.add.reduce(blk.reshape(3, nc, w), axis=2).T
        if enc is not None:
            eb = ebuf[:, :nc * w]
            lo = max(s0 - 1, 0)
            e = np.asarray(enc[lo:s1], dtype=float)
            eb[:, :m] = 0.0
            if s0 == 0:
                np.abs(np.diff(e, axis=0).T, out=eb[:, 1:m])
            else:
                np.abs(np.diff(e, axis=0).T, out=eb[:, :m])
            eb[:, m:] = 0.0
            ebound[c0:c0 + nc] = np.add.reduce(eb.reshape(2, nc, w), axis=2).T
    pair = bound.copy()
    pair[:-1] += bound[1:]
    cand = np.sqrt(np.einsum("ij,ij->i", pair, pair)) >= limit * (1.0 - 1e-6)
    if ebound is not None:
        ep = ebound.copy()
        ep[:-1] += ebound[1:]
        cand |= np.max(ep, axis=1) >= limit * (1.0 - 1e-6)
    cand[-2:] = True
    return cand


def _runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """Index ranges ``[a, b)`` of the runs of True in ``mask``."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist()))


def match_procedure(detected: list[Detected], procedure: Procedure, *, segments: dict | None = None,
                    axis_tol: float = math.radians(5.0), angle_tol: float = math.radians(1.0),
                    stop_fraction: float = 0.9, time_tol: float = 5.0, source=None) -> list[dict]:
    """Rows of the match table (one per procedure step); refuses a mismatch."""
    steps = procedure.steps
    turns = [(i, s) for i, s in enumerate(steps) if s.kind == 1]
    atts = procedure.attitudes()
    if len(detected) != len(turns):
        what = "missing" if len(detected) < len(turns) else "extra"
        raise InputError(f"the data hold {len(detected)} turns, the procedure {procedure.name!r} {len(turns)} "
                         f"({what} turn{'s' if abs(len(detected) - len(turns)) > 1 else ''}); detected at t = "
                         + ", ".join(f"{d.start:.1f}" for d in detected[:12]) + (" ..." if len(detected) > 12 else "")
                         + " s", source=source, key="procedure",
                         fix="check that the log covers the whole procedure and that the procedure is the one run")
    rows = []
    seg_t0 = None
    if segments is not None:
        seg_t0 = np.asarray(segments["t0"], dtype=float)
        seg_kind = np.asarray(segments["kind"])
        seg_turn_t0 = seg_t0[seg_kind == 1]
    prev_end = 0.0
    for k, ((i, step), d) in enumerate(zip(turns, detected)):
        mat_bs = atts[i]
        rot_b = mat_bs @ d.rotation_s
        ang = float(np.linalg.norm(rot_b))
        want = AXES[step.axis]
        cosang = float(rot_b @ want) / max(ang, 1e-300)
        signed = float(rot_b @ want)
        stop_before = d.start - prev_end
        row = {"turn": k + 1, "step": i, "axis": step.axis, "angle_deg": math.degrees(step.angle),
               "measured_deg": math.degrees(signed), "axis_error_deg": math.degrees(math.acos(min(1.0, abs(cosang)))),
               "start": d.start, "end": d.end, "stop_before": stop_before}
        rows.append(row)
        if row["axis_error_deg"] > math.degrees(axis_tol):
            raise InputError(f"turn {k + 1} (t = {d.start:.1f} s) is about a wrong axis: "
                             f"{row['axis_error_deg']:.1f} deg from the procedure's base axis {step.axis}",
                             source=source, key=f"procedure.steps[{i}]", fix="check the procedure and the axis mapping")
        if abs(signed - step.angle) > angle_tol + d.missing:
            raise InputError(f"turn {k + 1} (t = {d.start:.1f} s) turned {math.degrees(signed):+.2f} deg about "
                             f"{step.axis}, the procedure says {math.degrees(step.angle):+g} deg", source=source,
                             key=f"procedure.steps[{i}]", fix="check the procedure, the gyro units and the axis mapping")
        want_stop = steps[i - 1].duration if i > 0 and steps[i - 1].kind == 0 else 0.0
        if want_stop and stop_before < stop_fraction * want_stop - 2.0:
            raise InputError(f"the stop before turn {k + 1} lasts {stop_before:.1f} s, the procedure says "
                             f"{want_stop:.0f} s", source=source, key=f"procedure.steps[{i - 1}]",
                             fix="a stop too short: the unit moved, or the procedure is not the one run")
        if seg_t0 is not None and k < len(seg_turn_t0) and abs(d.start - seg_turn_t0[k]) > time_tol:
            raise InputError(f"turn {k + 1} starts at t = {d.start:.1f} s in the data, at "
                             f"{seg_turn_t0[k]:.1f} s in the segment table", source=source,
                             key="meta.segments", fix="rebuild the segment table from the data")
        prev_end = d.end
    return rows


def format_match(rows: list[dict]) -> str:
    head = f"{'turn':>4} {'axis':>4} {'angle':>8} {'measured':>9} {'axis err':>8} {'start s':>9} {'stop before s':>13}"
    lines = [head, "-" * len(head)]
    for r in rows:
        lines.append(f"{r['turn']:>4} {r['axis']:>4} {r['angle_deg']:>+8.1f} {r['measured_deg']:>+9.3f} "
                     f"{r['axis_error_deg']:>8.3f} {r['start']:>9.1f} {r['stop_before']:>13.1f}")
    return "\n".join(lines)
