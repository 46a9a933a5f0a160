"""Reduce a calibration dataset to block sums: the sufficient statistics of the fit.

The samples of each stop are cut into a few consecutive *blocks* (default about 5 min
each), every turn into three (the specific force turns with the IMU, and its profile
over the turn carries the accelerometer scale factor of the axis it sweeps). For each block the fit keeps the sums of the angular and
velocity increments (``(n_blocks, 3)`` each), its sample range and time span; the white
noise of the sum of ``n`` increments has variance ``n sigma^2``, so the block sums carry
the whole likelihood of a model whose mean varies little within a block (the Earth rate,
biases and fields are constant in a stop, the thermal transient has a time constant of
hours). The noise of each axis is estimated from the scatter of the samples about their
block means inside the stops (millions of degrees of freedom), so the fit needs no noise
density from a data sheet.

Times: sample ``k`` covers ``[k dt, (k + 1) dt]``. A block is a range of whole samples;
where a segment boundary does not fall on a sample boundary the model integrates across
it exactly (see :mod:`rins_cal.fit.model`), so nothing is lost or approximated here.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from ..config import InputError

__all__ = ["Segments", "BlockStats", "reduce_dataset", "segments_from_meta", "NOISE_FLOOR"]

#: lower bounds on the estimated noise densities (gyro rad/sqrt(s), accel m/s/sqrt(s)):
#: 2e-5 deg/sqrt(h) and 0.1 ug/sqrt(Hz), far below any navigation-grade sensor; a
#: noise-free simulated sensor (the paper gives no accelerometer noise) would otherwise
#: get an infinite weight
NOISE_FLOOR = (1e-10, 1e-6)


@dataclass
class Segments:
    """The procedure's piecewise attitude (base frame), one row per segment."""

    t0: np.ndarray          # (m,) s
    duration: np.ndarray    # (m,) s
    kind: np.ndarray        # (m,) 0 stop, 1 turn
    axis_b: np.ndarray      # (m, 3) turn axis in b
    rate: np.ndarray        # (m,) signed turn rate, rad/s
    mat_bs0: np.ndarray     # (m, 3, 3) attitude at the segment start
    label: np.ndarray       # (m,) stop attitude index, -1 in turns
    field_b: np.ndarray     # (m, 3) applied (coil) field in b, T
    gimbal_axis: np.ndarray | None = None   # (m,) 0 outer, 1 inner, -1 stop (where the table records it)

    def __len__(self):
        return len(self.t0)

    @property
    def end(self) -> float:
        return float(self.t0[-1] + self.duration[-1])


def segments_from_meta(meta: dict, source=None) -> Segments:
    seg = meta.get("segments")
    if not seg:
        raise InputError("the dataset has no segment table (the attitude history of the procedure)",
                         source=source, fix="make calibration datasets with rins-cal simulate --procedure")
    m = len(seg["t0"])
    field_b = np.array(seg.get("field_b", np.zeros((m, 3))), dtype=float).reshape(m, 3)
    gax = seg.get("gimbal_axis")
    return Segments(np.array(seg["t0"], dtype=float), np.array(seg["duration"], dtype=float),
                    np.array(seg["kind"], dtype=np.int64), np.array(seg["axis_b"], dtype=float).reshape(m, 3),
                    np.array(seg["rate"], dtype=float), np.array(seg["mat_bs0"], dtype=float).reshape(m, 3, 3),
                    np.array(seg["label"], dtype=np.int64), field_b,
                    None if gax is None or len(gax) != m else np.array(gax, dtype=np.int64))


@dataclass
class BlockStats:
    """Block sums of one calibration dataset and what the fit needs to model them."""

    segments: Segments
    dt: float
    start: np.ndarray        # (B,) first sample of each block
    count: np.ndarray        # (B,) number of samples
    seg: np.ndarray          # (B,) segment the block belongs to (its first sample's)
    sum_dtheta: np.ndarray   # (B, 3) rad
    sum_dv: np.ndarray       # (B, 3) m/s
    sigma_gyro: np.ndarray   # (3,) per-sample noise of dtheta, rad
    sigma_accel: np.ndarray  # (3,) per-sample noise of dv, m/s
    noise_dof: int
    n_samples: int
    meta: dict = field(default_factory=dict)
    pure: np.ndarray | None = None   # (B,) block wholly inside its segment
    quant_gyro: np.ndarray | None = None    # (3,) rms of the carried quantisation remainder, rad
    quant_accel: np.ndarray | None = None   # (3,) m/s
    noise_fit: dict = field(default_factory=dict)   # the block-length analysis behind the noise
    times: np.ndarray | None = None   # (B, 2) start and end of each block on the sample clock, s
    gaps: np.ndarray | None = None    # (g, 3) block, start, end of each dropped sample inside a block
    path: Segments | None = None      # the segments with every turn along its measured path (fit.path)
    path_parent: np.ndarray | None = None   # (m',) segment of each path piece
    turn_angle: np.ndarray | None = None    # (m,) signed angle of each turn segment, rad
    timing: dict = field(default_factory=dict)      # what the time stamps gave

    @property
    def t_lo(self) -> np.ndarray:
        return self.start * self.dt if self.times is None else self.times[:, 0]

    @property
    def t_hi(self) -> np.ndarray:
        return (self.start + self.count) * self.dt if self.times is None else self.times[:, 1]

    @property
    def is_stop(self) -> np.ndarray:
        """Blocks wholly inside a stop."""
        stop = self.segments.kind[self.seg] == 0
        return stop if self.pure is None else stop & self.pure

    @property
    def arw(self) -> np.ndarray:
        """Estimated angle random walk, rad/sqrt(s)."""
        return self.sigma_gyro / math.sqrt(self.dt)

    @property
    def vrw(self) -> np.ndarray:
        """Estimated velocity random walk, m/s/sqrt(s)."""
        return self.sigma_accel / math.sqrt(self.dt)


def _block_edges(segs: Segments, t_end: np.ndarray, dt: float, block_time: float,
                 turn_blocks: int, t_start: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sample edges of the blocks, the segment of each block, and whether the block lies
    wholly inside its segment (a sample that straddles a segment boundary is a block of its
    own: the model integrates across the boundary, the noise estimate leaves it out).
    ``t_end`` (n,) is the end time of each sample on the sample clock (gaps where samples
    were dropped)."""
    n = len(t_end)
    eps = 1e-6 * dt
    t_start = t_end - dt if t_start is None else t_start
    edges = [0]
    owner: list[int] = []
    pure: list[bool] = []
    for i in range(len(segs)):
        a = segs.t0[i]
        b = segs.t0[i] + segs.duration[i]
        k0 = max(int(np.searchsorted(t_start, a - eps, side="left")), edges[-1])
        k1 = n if i == len(segs) - 1 else min(int(np.searchsorted(t_end, b + eps, side="right")), n)
        if k0 > edges[-1]:                       # samples straddling the previous boundary
            edges.append(k0)
            owner.append(max(i - 1, 0))
            pure.append(False)
        if k1 <= k0:
            continue
        if segs.kind[i] == 1:
            nb = max(1, min(turn_blocks, k1 - k0))
        else:
            nb = max(1, int(round((k1 - k0) * dt / block_time)))
        cuts = np.linspace(k0, k1, nb + 1).round().astype(np.int64)
        for c in cuts[1:]:
            if c > edges[-1]:
                edges.append(int(c))
                owner.append(i)
                pure.append(True)
    if edges[-1] < n:
        edges.append(n)
        owner.append(len(segs) - 1)
        pure.append(False)
    return np.array(edges, dtype=np.int64), np.array(owner, dtype=np.int64), np.array(pure, dtype=bool)


def sample_clock(data, source=None) -> tuple[np.ndarray, np.ndarray, dict]:
    """End time of each sample on the IMU's own clock and its nominal index.

    Without time stamps the samples are contiguous: ``t_k = (k + 1) dt``. With them (a real
    log, or the simulator's timing), the stamps carry jitter but the IMU samples on a steady
    clock: the nominal index is the rounded stamp, a gap of more than half a sample between
    stamps is a dropped sample, and the samples sit on the nominal clock
    ``t_k = (k + 1) dt``, so the block lengths and the Earth-rate integration use the sample
    clock, not the jittered stamps (the least-squares interval of the stamps is reported and
    must agree with the rate to 1e-3). Returns (t_end (n,), index (n,) or None where it is
    ``arange(n)`` (no stamps), summary)."""
    dt = data.dt
    n = data.n
    ts = getattr(data, "t_stamp", None)
    if ts is None:           # (k + 1) dt, formed in place: one array, not three; the index is k itself
        t_end = np.arange(1.0, n + 1.0)
        np.multiply(t_end, dt, out=t_end)
        return t_end, None, {}
    ts = np.asarray(ts, dtype=float)
    k = np.round((ts - ts[0]) / dt).astype(np.int64) + int(round(ts[0] / dt - 1.0))
    if np.any(np.diff(k) < 1):
        raise InputError("two time stamps fall on the same sample of the nominal rate", source=source,
                         key="t_stamp", fix="check the rate of the log against its time stamps")
    A = np.stack([np.ones(n), k.astype(float)], axis=1)
    (_, dt_fit), *_ = np.linalg.lstsq(A, ts, rcond=None)
    if abs(dt_fit / dt - 1.0) > 1e-3:
        raise InputError(f"the time stamps advance by {dt_fit:.6g} s a sample, the rate says {dt:.6g} s",
                         source=source, key="t_stamp", fix="give the log's true rate")
    t_end = (k + 1.0) * dt
    resid = ts - t_end
    summary = {"samples": int(n), "dropped": int(k[-1] - k[0] + 1 - n), "jitter_rms": float(np.std(resid)),
               "jitter_peak_to_peak": float(np.ptp(resid)), "stamp_offset": float(np.mean(resid)),
               "interval_from_stamps": float(dt_fit),
               "method": "sample index from the rounded stamps on the nominal clock; gaps = dropped samples"}
    return t_end, k, summary


#: samples from which the fit's two triads (and the turn search beside the graph's fit) are
#: computed in a forked process: below, the fork costs about as much as it saves
FORK_SAMPLES = 1_000_000


def reduce_dataset(data, *, block_time: float = 300.0, turn_blocks: int = 3, source=None,
                   wobble: tuple | None = None) -> BlockStats:
    """Block sums and noise estimates of an :class:`~rins_cal.simulate.ImuData`. ``wobble``
    (sigma rad, tau s): a Gauss-Markov base wobble that the fit models as states; its rate,
    which the gyros see, is taken out of the gyro noise estimate (it would otherwise be
    counted twice: as white noise and as the states)."""
    segs = segments_from_meta(data.meta, source)
    dt = data.dt
    n = data.n
    t_end, k_nom, timing = sample_clock(data, source)
    if abs(segs.end - t_end[-1]) > 1.5 * dt:
        raise InputError(f"the segment table covers {segs.end:g} s but the data {t_end[-1]:g} s",
                         source=source, fix="the dataset is inconsistent: regenerate it")
    t_start = t_end - dt                     # formed once: the block edges and the turn paths search it
    edges, owner, pure = _block_edges(segs, t_end, dt, block_time, turn_blocks, t_start)
    starts = edges[:-1]
    counts = np.diff(edges)
    times = np.stack([t_end[starts] - dt, t_end[edges[1:] - 1]], axis=1)
    gaps = []
    gapped = [] if k_nom is None else np.flatnonzero((k_nom[edges[1:] - 1] - k_nom[starts] + 1) != counts)
    for b in gapped:
        kk = k_nom[starts[b]:edges[b + 1]]
        for j in np.flatnonzero(np.diff(kk) > 1):
            for m in range(int(kk[j]) + 1, int(kk[j + 1])):
                ke = t_end[starts[b] + j] + (m - kk[j]) * dt
                gaps.append((b, ke - dt, ke))
    gaps = np.array(gaps, dtype=float).reshape(-1, 3)
    stop = (segs.kind[owner] == 0) & pure
    dof = int(np.sum(counts[stop] - 1))
    if dof < 10:
        raise InputError("too few samples in the stops to estimate the sensor noise", source=source,
                         fix="record longer stops or a higher sample rate")
    ranges = [(int(a), int(a + c)) for a, c, s in zip(starts, counts, stop) if s]
    lengths = noise_lengths(dt)
    # one pass over each triad: the block sums and the moments of the noise analysis
    # together; on a large dataset the accelerometers' in a forked process beside the
    # gyros' (the same numbers as one after the other)
    def triad(x, wob):
        sums, mom = block_pass(x, starts, counts, stop, lengths)
        return sums, noise_from_block_lengths(x, ranges, dt, wobble=wob, moments=mom)

    from ..parallel import Forked
    accel = Forked(triad, data.dv, None, fork=n >= FORK_SAMPLES)
    try:
        sg, (var_g, rq_g, fit_g) = triad(data.dtheta, wobble)
    finally:
        sa, (var_a, rq_a, fit_a) = accel.result()
    sig_g = np.maximum(np.sqrt(var_g), NOISE_FLOOR[0] * math.sqrt(dt))
    sig_a = np.maximum(np.sqrt(var_a), NOISE_FLOOR[1] * math.sqrt(dt))
    path, parent, angles, sources, nodes = _turn_paths(data, segs, t_end, k_nom, fit_g["quantum"], t_start)
    st = BlockStats(segs, dt, starts, counts, owner, sg, sa, sig_g, sig_a, dof, n, data.meta, pure,
                    rq_g, rq_a, {"gyro": fit_g, "accel": fit_a}, times, gaps, path, parent, angles, timing)
    st.path_source = sources
    var_e = _encoder_stop_variance(data, ranges)
    st.path_edges, st.path_extra = _path_edges(st, sources, var_e)
    st.path_extra_accel = _path_accel_variance(st, sources, nodes, _path_tolerance(fit_g["quantum"]), var_e)
    return st


def _encoder_stop_variance(data, ranges) -> np.ndarray | None:
    """The encoder's scatter (2,) in the stops (``ranges``: their sample ranges), or None
    without an encoder channel."""
    enc = getattr(data, "encoder", None)
    if enc is None or not ranges:
        return None
    e = np.unwrap(np.asarray(enc, dtype=float), axis=0)
    return np.mean([np.var(e[a:b], axis=0) for a, b in ranges], axis=0)


def _path_edges(st, sources, var_e):
    """Per block: how many of its edges lie inside a turn whose path came from the gyros (the
    degrees of freedom the path takes from the gyro turn blocks), and the variance (B, 3) the
    encoder's noise (``var_e``, :func:`_encoder_stop_variance`) adds to the gyro turn blocks
    along the turn axis."""
    B = len(st.start)
    n_edge = np.zeros(B, dtype=np.int64)
    extra = np.zeros((B, 3))
    segs = st.segments
    lo, hi = st.t_lo, st.t_hi
    for i in np.flatnonzero(segs.kind == 1):
        if not sources or sources[i] not in ("gyro", "encoder"):
            continue
        ta, tb = segs.t0[i], segs.t0[i] + segs.duration[i]
        tol = 1e-6 * st.dt
        for b in range(B):
            inner = int(ta + tol < lo[b] < tb - tol) + int(ta + tol < hi[b] < tb - tol)
            if not inner:
                continue
            if sources[i] == "gyro":
                n_edge[b] += int(ta + tol < hi[b] < tb - tol)      # each inner edge once
            elif var_e is not None:
                ax = np.abs(segs.mat_bs0[i].T @ segs.axis_b[i])
                extra[b, int(np.argmax(ax))] += inner * float(np.max(var_e))
    return n_edge, extra


def _path_accel_variance(st, sources, nodes, tolerance: float, var_e) -> np.ndarray:
    """The variance (B, 3) that the error of the measured turn paths (:mod:`rins_cal.fit.path`)
    adds to the accelerometer block sums.

    An angle error ``e(t)`` about the turn axis ``a`` (fixed in the IMU) turns the specific
    force at rest ``f`` (gravity) by ``e (a x f)``; in the IMU frame that direction ``d(t)``
    rotates with the turn, so a block's sum moves by the integral of ``e(t) d(t)`` over its
    part of the turn. Two errors are counted, first order, independent:

    * **within the samples**: the data give the angle at the sample ends only, so the curve
      between them follows the slopes of :func:`rins_cal.fit.path._slopes`, each with an
      error of known variance (zero along a constant rate, a ramp's share at its edges: a
      1 s ramp at 1 Hz moved the first and last blocks of a horizontal-axis turn by 0.04 m/s
      before the end slopes had three points, 70 sigma of a 20 ug/sqrt(Hz) accelerometer).
      A slope error ``dm`` at a node changes the integral of the angle over the interval after
      it by ``h^2 dm / 12`` and over the one before by ``-h^2 dm / 12``;
    * **of the angle itself**, slowly varying: read from the gyros, their white noise summed
      and pinned to the turn's angle at both ends (a Brownian bridge: mean square
      ``sigma_rate^2 t (D - t) / D`` at ``t`` s into a turn of ``D`` s, ``sigma_rate^2 D / 6``
      on average); read from an encoder, the encoder's
      scatter in the stops; plus ``tolerance^2 / 3`` of the simplified curve. 0.001 deg/sqrt(h)
      of ARW is 0.13 arcsec rms over a 30 s turn, 6e-5 m/s in a 10 s block: a tenth of a
      navigation-grade accelerometer's noise over the block, but 20 times the noise floor of a
      noise-free one (the paper's idealised table), whose turn blocks the robust loss rejected
      as spikes without it."""
    from .. import earth
    B = len(st.start)
    out = np.zeros((B, 3))
    segs = st.segments
    lat, alt, mat_nb = _site_base(st.meta)
    f_b = mat_nb.T @ -earth.gravity_n(lat, alt)               # the specific force at rest, base frame
    var_rate = st.sigma_gyro ** 2 / st.dt                     # (3,) white rate noise, rad^2/s
    edges = np.append(st.t_lo, st.t_hi[-1]) if B else np.zeros(1)
    for i in np.flatnonzero(segs.kind == 1):
        if not nodes or nodes[i] is None:                     # no measured path (fit.path: nodes with one)
            continue
        t, y, v = nodes[i]
        a_b = segs.axis_b[i]
        a_s = segs.mat_bs0[i].T @ a_b
        h = np.diff(t)
        mid = 0.5 * (y[1:] + y[:-1])
        # d of each interval, in the IMU frame at the interval's middle angle:
        # (R(a, m) M0)^T (a x f) = M0^T (w cos m - (a x w) sin m), w = a x f perpendicular to a
        w = np.cross(a_b, f_b)
        aw = np.cross(a_b, w)
        d = (np.cos(mid)[:, None] * w - np.sin(mid)[:, None] * aw) @ segs.mat_bs0[i]
        blk = np.clip(np.searchsorted(edges, 0.5 * (t[1:] + t[:-1]), side="right") - 1, 0, B - 1)
        # within the samples: node j's slope error, through the interval after it and the one before
        per_slope = d * (h ** 2 / 12.0)[:, None]               # (k, 3) per unit slope error
        after = np.zeros((len(t), 3))
        before = np.zeros((len(t), 3))
        after[:-1] = per_slope
        before[1:] = -per_slope
        b_after = np.append(blk, -1)
        b_before = np.insert(blk, 0, -1)
        same = b_after == b_before
        both = (after + before) ** 2 * v[:, None]
        np.add.at(out, b_after[same], both[same])
        for side, bb in ((after, b_after), (before, b_before)):
            sel = ~same & (bb >= 0)
            np.add.at(out, bb[sel], side[sel] ** 2 * v[sel, None])
        # the angle itself, through the integral of d over the block
        c = d * h[:, None]                                      # (k, 3) the block sum per unit angle error
        D = float(t[-1] - t[0])
        q = float(a_s ** 2 @ var_rate) if sources[i] == "gyro" else 0.0
        e_enc = float(np.max(var_e)) if (sources[i] == "encoder" and var_e is not None) else 0.0
        for r0, r1 in _runs(blk):
            b_, C = int(blk[r0]), c[r0:r1]
            tail = np.cumsum(C[::-1], axis=0)[::-1]             # sum of c from each interval to the block end
            t0 = float(t[r0]) - float(t[0])
            # gyro: a random walk pinned at both ends, its variance at the block start times the
            # whole sum, and each increment inside the block (variance q h) through what follows
            out[b_] += q * t0 * (D - t0) / D * tail[0] ** 2 + q * (h[r0:r1, None] * tail ** 2).sum(axis=0)
            out[b_] += e_enc * (C ** 2).sum(axis=0)           # encoder: its noise, sample by sample
            out[b_] += tolerance ** 2 / 3.0 * tail[0] ** 2    # the simplified curve: taken as a constant
    return out


def _runs(x: np.ndarray):
    """(start, stop) of each run of equal values in ``x``."""
    cut = np.flatnonzero(np.diff(x)) + 1
    return zip(np.concatenate([[0], cut]), np.concatenate([cut, [len(x)]]))


def _path_tolerance(quantum) -> float:
    """The tolerance of the simplified turn paths, rad: the base one plus the gyro quantum."""
    from .path import PATH_TOLERANCE
    return PATH_TOLERANCE + float(np.max(quantum))


def _site_base(meta: dict) -> tuple[float, float, np.ndarray]:
    """Latitude (rad), height (m) and the nominal ``mat_nb`` of the dataset's meta."""
    site = meta.get("site") or {}
    return (float(site.get("lat", 0.0)), float(site.get("alt", 0.0)),
            np.array(meta.get("base_nominal", np.eye(3)), dtype=float))


def _turn_paths(data, segs, t_end, k_nom, quantum, t_start=None):
    """The turns along their measured paths (:mod:`rins_cal.fit.path`)."""
    from .. import earth
    from .path import turn_paths
    if not np.any(segs.kind == 1):
        return None, None, np.zeros(len(segs)), [], []
    lat, _, mat_nb = _site_base(data.meta)
    w_n = earth.earth_rate_n(lat)
    return turn_paths(segs, t_end, data.dt, data.dtheta, mat_nb.T @ w_n, encoder=getattr(data, "encoder", None),
                      k_nominal=k_nom, tolerance=_path_tolerance(quantum), t_start=t_start)


#: sums of this many samples are compared (at most ``MAX_NOISE_SPAN`` seconds long)
NOISE_LENGTHS = tuple(sorted({int(round(1.5 ** k)) for k in range(0, 40)}))
MAX_NOISE_SPAN = 300.0


def detect_quantum(x: np.ndarray, max_samples: int = 200_000) -> np.ndarray:
    """Per axis: the quantum ``q`` if every increment is a whole multiple of one (pulse
    counts times a scale, as an RLG or a V/F converter delivers them), else 0."""
    out = np.zeros(x.shape[1])
    step = max(1, x.shape[0] // max_samples)
    sub = np.abs(x[::step]).T.copy()          # the rows looked at, gathered once
    for c in range(x.shape[1]):
        v = sub[c]
        nz = v[v > 0]
        if nz.size < 10:
            continue
        m = float(nz.min())
        d = np.arange(1, 257)           # the smallest increment is d quanta
        q = m / d
        cand = np.arange(len(q))
        for head in (nz[:50], nz[:2000]):            # every candidate at once, on the first samples
            k = head[:, None] / q[None, cand]
            cand = cand[np.max(np.abs(k - np.round(k)), axis=0) < 1e-6]
        for j in cand:
            if _is_lattice(nz, float(q[j])):
                out[c] = float(q[j])
                break
    return out


def _is_lattice(v, q) -> bool:
    k = v / q
    return bool(np.max(np.abs(k - np.round(k))) < 1e-6)


def noise_lengths(dt: float) -> list[int]:
    """The sum lengths (samples) that the noise analysis compares at sample interval ``dt``."""
    return [L for L in NOISE_LENGTHS if L * dt <= MAX_NOISE_SPAN] or [1]


def noise_from_block_lengths(x: np.ndarray, ranges, dt: float, wobble: tuple | None = None, moments=None):
    """White noise and quantisation of one sensor triad from sums of ``L`` samples.

    Inside the stops the differences of adjacent sums of ``L`` samples,
    ``D = S_{j+1} - S_j``, cancel everything that is constant or linear in time (the Earth
    rate, gravity, biases, the thermal transient). With white noise of per-sample variance
    ``s2`` and increments counted in quanta with the remainder carried (a remainder ``r``
    of variance ``rq2`` at each edge, ``S_j = T_j + r_end - r_start``),
    ``E[D^2] = 2 L s2 + 6 rq2``: white noise grows with ``L``, quantisation does not (the
    sample scatter alone, ``L = 1``, would count quantisation as white noise). Where the
    increments are whole multiples of a quantum ``q`` (:func:`detect_quantum`),
    ``rq2 = q^2 / 12`` and ``s2`` is read from the lengths where white noise carries at least
    half of ``E[D^2]`` (at 100 Hz with a 1 arcsec quantum that is beyond a minute: the
    remainder is a slow sawtooth at short lengths, not a random number); otherwise both are
    fitted by least squares over the lengths. Lengths go to 5 min (factors of 1.5), where a
    bias instability of hours is still negligible in a difference. ``moments``: the sums of
    squared differences and their counts for these ranges, where :func:`block_pass` has
    already formed them (else they are formed here). Returns (s2 (3,), rms remainder (3,),
    table).
    """
    lengths = noise_lengths(dt)
    if moments is None:
        starts = np.array([a for a, _ in ranges], dtype=np.int64)
        counts = np.array([b - a for a, b in ranges], dtype=np.int64)
        _, moments = block_pass(x, starts, counts, np.ones(len(ranges), dtype=bool), lengths)
    ms, cnt = moments
    ok = cnt > 0
    if not np.any(ok):
        raise InputError("the stops are too short to estimate the sensor noise", fix="record longer stops")
    Ls = np.array(lengths, dtype=float)[ok]
    n_ok = cnt[ok]
    msd = ms[ok] / n_ok[:, None]
    if wobble is not None and wobble[0] > 0:
        sw, tw = wobble
        rho = np.exp(-np.array(lengths, dtype=float)[ok] * dt / tw)
        rho2 = rho * rho
        msd = np.maximum(msd - (sw * sw * (6.0 - 8.0 * rho + 2.0 * rho2))[:, None], 0.05 * msd)
    quantum = detect_quantum(x)
    s2 = np.zeros(3)
    rq2 = np.zeros(3)
    A = np.stack([2.0 * Ls, np.full(len(Ls), 6.0)], axis=1)
    for c in range(3):
        if quantum[c] > 0:
            rq2[c] = quantum[c] ** 2 / 12.0
            white = msd[:, c] - 6.0 * rq2[c]
            use = (white > 0.5 * msd[:, c]) & (n_ok >= 10)
            if not np.any(use):
                use = np.zeros(len(Ls), dtype=bool)
                use[np.argmax(Ls * (n_ok >= 3))] = True
            est = np.maximum(white[use], 0.0) / (2.0 * Ls[use])
            # inverse-variance weights: var(est) ~ 2 msd^2 / (n (2L)^2)
            w = n_ok[use] * (2.0 * Ls[use]) ** 2 / np.maximum(msd[use, c], 1e-300) ** 2
            s2[c] = float(np.sum(w * est) / np.sum(w))
        else:
            w = np.sqrt(n_ok) / np.maximum(msd[:, c], 1e-300)
            s2[c], rq2[c] = _nnls2(A * w[:, None], msd[:, c] * w)
    table = {"lengths": Ls.astype(int).tolist(), "mean_square_difference": msd.tolist(), "count": n_ok.tolist(),
             "quantum": quantum.tolist(), "model": "E[(S_j+1 - S_j)^2] = 2 L s2 + 6 rq2"}
    return s2, np.sqrt(rq2), table


#: blocks of equal length that :func:`block_pass` treats together (numpy's per-call cost shared)
_GROUP = 8


def block_pass(x: np.ndarray, starts: np.ndarray, counts: np.ndarray, noise: np.ndarray,
               lengths) -> tuple[np.ndarray, tuple[np.ndarray, np.ndarray]]:
    """One pass over a triad ``x`` (n, 3): the sum of each block (B, 3) and, over the blocks
    where ``noise`` is set, the sums of ``(S_j+1 - S_j)^2`` of the block's centred data for
    sums ``S_j`` of ``L`` consecutive samples (``(len(lengths), 3)``), with their counts: the
    moments of :func:`noise_from_block_lengths`.

    Blocks of equal length (the stops' blocks mostly are) go in groups of ``_GROUP``: each
    is copied once, axis by axis, into a row of a contiguous buffer allocated once (a fresh
    process pays for every new page it touches; the group stays in the cache) and summed
    there pairwise (numpy's sum along a contiguous axis). The sums ``S_j`` are differences
    of the block's centred cumulative sum taken at every ``L``-th sample (``L = 1``: the
    samples themselves). No numba: its start-up would cost a fresh ``rins-cal fit`` more
    than the whole reduction."""
    k = x.shape[1]
    sums = np.empty((len(starts), k))
    ms = np.zeros((len(lengths), k))
    cnt = np.zeros(len(lengths))
    if len(starts) == 0:
        return sums, (ms, cnt)
    starts = np.asarray(starts, dtype=np.int64)
    counts = np.asarray(counts, dtype=np.int64)
    noise = np.asarray(noise, dtype=bool)
    for b in np.flatnonzero(~noise):                      # turn and boundary blocks: sums only
        sums[b] = np.add.reduce(np.ascontiguousarray(x[starts[b]:starts[b] + counts[b]].T), axis=1)
    idx = np.flatnonzero(noise)
    if idx.size == 0:
        return sums, (ms, cnt)
    width = int(np.max(counts[idx]))
    rows = _GROUP * k
    col = np.empty((rows, width))
    cs = np.zeros((rows, width + 1))
    d1 = np.empty((rows, width))
    d2 = np.empty((rows, width))
    part = np.empty(rows)
    order = idx[np.argsort(counts[idx], kind="stable")]
    groups = []
    for b in order.tolist():
        if groups and counts[groups[-1][0]] == counts[b] and len(groups[-1]) < _GROUP:
            groups[-1].append(b)
        else:
            groups.append([b])
    for grp in groups:
        n = int(counts[grp[0]])
        r = len(grp) * k
        blk = col[:r, :n]
        for g, b in enumerate(grp):
            np.copyto(blk[g * k:(g + 1) * k], x[starts[b]:starts[b] + n].T)
        tot = np.add.reduce(blk, axis=1)
        sums[grp] = tot.reshape(len(grp), k)
        np.subtract(blk, (tot / n)[:, None], out=blk)      # centred: the cumulative sum stays small
        np.cumsum(blk, axis=1, out=cs[:r, 1:n + 1])
        for i, L in enumerate(lengths):
            m = n // L
            if m < 3:
                continue
            if L == 1:
                s_ = blk
            else:
                e = cs[:r, 0:m * L + 1:L]                        # the m + 1 edges of the sums
                s_ = np.subtract(e[:, 1:], e[:, :-1], out=d1[:r, :m])
            d = np.subtract(s_[:, 1:], s_[:, :-1], out=d2[:r, :m - 1])     # S_j+1 - S_j
            np.einsum("ij,ij->i", d, d, out=part[:r])
            ms[i] += part[:r].reshape(len(grp), k).sum(axis=0)
            cnt[i] += (m - 1) * len(grp)
    return sums, (ms, cnt)


def _nnls2(A, y):
    """Non-negative least squares with two unknowns (the active sets, best kept)."""
    best = None
    for act in ((0, 1), (0,), (1,)):
        sub = A[:, act]
        x, *_ = np.linalg.lstsq(sub, y, rcond=None)
        if np.any(x < 0):
            continue
        full = np.zeros(2)
        full[list(act)] = x
        r = float(np.sum((A @ full - y) ** 2))
        if best is None or r < best[0]:
            best = (r, full)
    return best[1] if best is not None else np.zeros(2)
