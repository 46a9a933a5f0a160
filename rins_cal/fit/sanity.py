"""Refuse data that cannot be a calibration recording, before fitting it (exit 2 in the CLI).

Gravity and the Earth rate give the scale: in the stops the mean specific force has the
magnitude g and the mean angular rate the magnitude of the Earth rate (15 deg/h; a
navigation-grade bias is a fraction of a percent of it), whatever the attitude. Increments
in degrees read 57 times too large, rates instead of increments 1/dt times too large.
"""
from __future__ import annotations

import math

import numpy as np

from .. import earth
from ..config import InputError

__all__ = ["check_data", "check_meta", "check_scale"]

_RATIOS = ((180.0 / math.pi, "degrees instead of radians"), (math.pi / 180.0, "radians read as degrees"),
           (1.0 / 9.80665, "units of g instead of m/s"), (9.80665, "m/s read as g"))


def check_meta(meta: dict, source=None) -> None:
    site = meta.get("site")
    if not isinstance(site, dict) or any(k not in site for k in ("lat", "lon", "alt")):
        raise InputError("the dataset meta has no complete 'site' (lat, lon, alt in rad, rad, m)", source=source,
                         key="meta.site", fix="add \"site\": {\"lat\": ..., \"lon\": ..., \"alt\": ...} (radians, metres)")
    for k in ("lat", "lon", "alt"):
        v = site[k]
        if not isinstance(v, (int, float)) or not math.isfinite(v):
            raise InputError(f"site.{k} is {v!r}, not a finite number", source=source, key=f"meta.site.{k}")
    seg = meta.get("segments")
    if isinstance(seg, dict):
        for k in ("t0", "duration", "kind", "axis_b", "rate", "mat_bs0", "label"):
            if k not in seg:
                raise InputError(f"the segment table has no '{k}'", source=source, key=f"meta.segments.{k}",
                                 fix="see docs/file-formats.md for the segment table")
            try:
                a = np.asarray(seg[k], dtype=float)
            except (TypeError, ValueError):
                raise InputError(f"segments.{k} is not numeric", source=source, key=f"meta.segments.{k}") from None
            if not np.all(np.isfinite(a)):
                i = int(np.flatnonzero(~np.isfinite(a.reshape(len(a), -1)).any(axis=1))[0])
                raise InputError(f"segments.{k} has NaN or inf (segment {i})", source=source,
                                 key=f"meta.segments.{k}[{i}]", fix="repair the segment table")


#: samples looked at first by :func:`_any_chunk`, growing fourfold from chunk to chunk
_HEAD = 4096


def _any_chunk(a, test) -> bool:
    """Whether ``test`` holds for some chunk of ``a``, looked at from the start in growing
    chunks and stopping at the first that passes (a record that is not all zero or not
    constant shows it within its first stop: noise-free increments are constant there)."""
    c0, size = 0, _HEAD
    while c0 < len(a):
        if test(a[c0:c0 + size]):
            return True
        c0, size = c0 + size, size * 4
    return False


def check_data(data, source=None, *, scale: bool = True) -> None:
    """NaN/inf, constant or all-zero data, and (``scale``) the scale of the increments.

    Each check looks at the whole record only where a cheap test cannot decide: the sum
    (one pass, no temporary) is finite for finite data (a member that
    :func:`rins_cal.dataset.read_dataset` has verified is not looked at again); a record
    that is not all zero or not constant shows it early, and the scan stops there.
    ``scale=False``: the scale is left to :func:`check_scale` on the block sums (the fit)."""
    check_meta(data.meta, source)
    for name in ("dtheta", "dv", "q_ns", "t_stamp", "encoder"):
        a = getattr(data, name, None)
        if a is None or getattr(a, "_rins_verified", False):
            continue
        a = np.asarray(a)
        if a.dtype.kind == "f" and math.isfinite(float(np.add.reduce(a, axis=None))):
            continue
        a = a.reshape(len(a), -1)
        bad = ~np.isfinite(a)
        if bad.any():
            k = int(np.flatnonzero(bad.any(axis=1))[0])
            raise InputError(f"{name} has NaN or inf ({int(bad.any(axis=1).sum())} samples, the first at sample {k})",
                             source=source, key=name, fix="repair or cut the log; the fit does not guess lost samples")
    for name in ("dtheta", "dv"):
        a = getattr(data, name)
        if not _any_chunk(a, lambda c: np.any(c)):
            raise InputError(f"{name} is all zero", source=source, key=name,
                             fix="the log holds no sensor data: check the column mapping of the import")
        first = a[0].copy()
        if not _any_chunk(a, lambda c: np.any(c != first)):
            raise InputError(f"{name} is the same in every sample", source=source, key=name,
                             fix="a sensor on a turning table cannot give constant increments: check the log")
    seg = data.meta.get("segments") or {}
    kind = np.asarray(seg.get("kind", []))
    if kind.size == 0 or not scale:
        return
    t0 = np.asarray(seg["t0"], dtype=float)
    dur = np.asarray(seg["duration"], dtype=float)
    dt = data.dt
    rates, forces = [], []
    find = _time_search(data)                           # on the time stamps where the log has them
    for a, d in zip(t0[kind == 0], dur[kind == 0]):
        k0 = find(a + dt, "left") + 1
        k1 = find(a + d, "right") - 1
        if k1 - k0 < 10:
            continue
        rates.append(np.linalg.norm(_mean(data.dtheta[k0:k1])) / dt)
        forces.append(np.linalg.norm(_mean(data.dv[k0:k1])) / dt)
    _check_scale(data.meta, dt, rates, forces, source)


def check_scale(stats, source=None) -> None:
    """The scale check of :func:`check_data` on the block sums of
    :func:`rins_cal.fit.stats.reduce_dataset` (no pass over the samples): the mean rate and
    specific force of each stop from the sums of its blocks."""
    segs = stats.segments
    rates, forces = [], []
    pure = stats.pure if stats.pure is not None else np.ones(len(stats.seg), dtype=bool)
    for i in np.flatnonzero(segs.kind == 0):
        sel = (stats.seg == i) & pure
        n = int(np.sum(stats.count[sel]))
        if n < 10:
            continue
        rates.append(np.linalg.norm(stats.sum_dtheta[sel].sum(axis=0) / n) / stats.dt)
        forces.append(np.linalg.norm(stats.sum_dv[sel].sum(axis=0) / n) / stats.dt)
    _check_scale(stats.meta, stats.dt, rates, forces, source)


def _median(values) -> float:
    """The median of a few numbers (``np.median`` imports ``numpy.ma``, 20-40 ms of a fresh fit)."""
    v = sorted(float(x) for x in values)
    n = len(v)
    return v[n // 2] if n % 2 else 0.5 * (v[n // 2 - 1] + v[n // 2])


def _check_scale(meta, dt, rates, forces, source) -> None:
    """The median stop rate and specific force against the site's Earth rate and gravity."""
    if not rates:
        return
    site = meta["site"]
    w_ie = float(np.linalg.norm(earth.earth_rate_n(float(site["lat"]))))
    g = float(np.linalg.norm(earth.gravity_n(float(site["lat"]), float(site["alt"]))))
    for what, meas, ref, tol, unit in (("angular rate", _median(rates), w_ie, 0.25, "rad/s"),
                                       ("specific force", _median(forces), g, 0.1, "m/s^2")):
        ratio = meas / ref
        if abs(ratio - 1.0) <= tol:
            continue
        guess = [txt for r, txt in _RATIOS if abs(ratio / r - 1.0) < tol]
        if abs(ratio * dt - 1.0) < tol:
            guess.append("rates instead of increments (multiply by the sample interval)")
        if abs(ratio / dt - 1.0) < tol:
            guess.append("increments read as rates")
        raise InputError(f"in the stops the mean {what} is {meas:.4g} {unit}, {ratio:.4g} x the "
                         f"{'Earth rate' if what == 'angular rate' else 'gravity'} of the site ({ref:.4g} {unit}): "
                         "these cannot be increments in SI units" + (f" (looks like {'; or '.join(guess)})" if guess else ""),
                         source=source, key="dtheta" if what == "angular rate" else "dv",
                         fix="increments in rad and m/s per sample; convert the units in the import mapping")


def _mean(x: np.ndarray) -> np.ndarray:
    """Mean of the rows of ``x`` (m, 3); einsum's sum, several times faster than numpy's
    row-by-row reduction over a C-ordered block."""
    return np.einsum("ij->j", x) / len(x)


def _time_search(data):
    """``find(t, side)``: ``np.searchsorted(data.time, t, side)`` without forming the time of
    every sample where the log has no stamps (``data.time`` is then ``(k + 1) / rate_hz``:
    the index is computed and checked against the same expression around it)."""
    stamps = getattr(data, "t_stamp", None)
    if stamps is not None:
        t_end = np.asarray(stamps, dtype=float)
        return lambda t, side: int(np.searchsorted(t_end, t, side=side))
    n, rate = data.n, float(data.rate_hz)

    def find(t, side):
        k = min(max(int(math.floor(t * rate)) - 1, 0), n)       # near the answer
        lo, hi = max(k - 4, 0), min(k + 4, n)
        near = (np.arange(lo, hi) + 1.0) / rate                  # as ImuData.time forms them
        j = lo + int(np.searchsorted(near, t, side=side))
        if (j == lo and lo > 0) or (j == hi and hi < n):         # not bracketed: the general way
            return int(np.searchsorted(data.time, t, side=side))
        return j
    return find
