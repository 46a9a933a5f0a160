"""The fit's fast paths (issue 13: a fresh ``rins-cal fit`` under 3 s) against plain reference
implementations: the arithmetic the fit had before, written the obvious way. Each reference is
what the fast path must reproduce: identically where only the work changed (the turn runs,
the quantum), to round-off where the order of a sum changed (pairwise in place of sequential)."""
from __future__ import annotations

import math
import zipfile

import numpy as np
import pytest

from rins_cal.config import InputError
from rins_cal.dataset import DatasetError, read_dataset, write_dataset
from rins_cal.fit.consistency import _dense_leverages, _Rows
from rins_cal.fit.segment import detect_turns
from rins_cal.fit.stats import NOISE_LENGTHS, _is_lattice, block_pass, detect_quantum, noise_from_block_lengths
from rins_cal.imudata import ImuData


def _detect_turns_reference(dtheta, dt, *, threshold=1e-3, window=0.5, merge_gap=1.0, t_end=None, encoder=None):
    """Every sample's window rate from one cumulative sum of the whole record (the former code)."""
    n = len(dtheta)
    t_end = (np.arange(n) + 1.0) * dt if t_end is None else np.asarray(t_end, dtype=float)
    w = max(1, int(round(window / dt)))
    cs = np.zeros((n + 1, 3))
    np.cumsum(dtheta, axis=0, out=cs[1:])
    lo = np.clip(np.arange(n) - w // 2, 0, n)
    hi = np.clip(lo + w, 0, n)
    moving = np.linalg.norm(cs[hi] - cs[lo], axis=1) / ((hi - lo) * dt) > threshold
    if encoder is not None:
        enc = np.unwrap(np.asarray(encoder, dtype=float), axis=0)
        ce = np.vstack([enc[:1], enc])
        moving |= np.max(np.abs(ce[hi] - ce[lo]), axis=1) / ((hi - lo) * dt) > threshold
    if not moving.any():
        return []
    edges = np.flatnonzero(np.diff(np.concatenate([[0], moving.astype(np.int8), [0]])))
    merged = [list(r) for r in zip(edges[0::2], edges[1::2])][:1]
    for a, b in list(zip(edges[0::2], edges[1::2]))[1:]:
        if a - merged[-1][1] <= int(round(merge_gap / dt)):
            merged[-1][1] = b
        else:
            merged.append([a, b])
    miss = np.zeros(n)
    miss[1:] = np.maximum(np.round(np.diff(t_end) / dt) - 1.0, 0.0)
    out = []
    for a, b in merged:
        a0, b0 = max(0, a - w), min(n, b + w)
        rot = cs[b0] - cs[a0]
        for k in np.flatnonzero(miss[a0 + 1:b0]) + a0 + 1:
            rot = rot + miss[k] * 0.5 * (dtheta[k - 1] + dtheta[k])
        out.append((float(t_end[a0] - dt), float(t_end[b0 - 1]), rot))
    return out


def _record(rng, n=60_000, dt=0.01, noise=2e-7, turns=((9_000, 90.0, 10.0), (30_000, -180.0, 20.0),
                                                       (50_000, 45.0, 5.0))):
    """Increments of a table at rest (Earth rate) with trapezoidal turns about z, white noise,
    and the encoder angle of the turning gimbal."""
    rate = np.zeros(n)
    for k0, ang, r in turns:
        m = int(round(abs(ang) / r / dt))
        ramp = np.minimum(1.0, np.minimum(np.arange(m) + 1, m - np.arange(m)) / 50.0)
        prof = ramp / ramp.sum() * math.radians(ang) / dt
        rate[k0:k0 + m] = prof
    dth = np.zeros((n, 3))
    dth[:, 2] = rate * dt
    dth += 7.3e-5 * dt * np.array([0.3, 0.6, 0.7]) + noise * rng.standard_normal((n, 3))
    enc = np.stack([np.cumsum(rate * dt) % (2 * math.pi) - math.pi, 1e-6 * rng.standard_normal(n)], axis=1)
    return dth, enc


@pytest.mark.parametrize("stamps", [False, True])
def test_turn_detection_equals_the_whole_record_reference(stamps):
    rng = np.random.default_rng(7)
    dth, enc = _record(rng)
    dt = 0.01
    t_end = None
    if stamps:                        # jitter and a few dropped samples, one of them inside a turn
        keep = np.ones(len(dth), dtype=bool)
        keep[[4_000, 9_200, 9_201, 33_333]] = False
        t_end = ((np.flatnonzero(keep) + 1.0) * dt + 1e-4 * rng.standard_normal(keep.sum()))
        dth, enc = dth[keep], enc[keep]
    for e in (None, enc):
        got = detect_turns(dth, dt, t_end=t_end, encoder=e)
        ref = _detect_turns_reference(dth, dt, t_end=t_end, encoder=e)
        assert len(got) == len(ref) == 3
        for g, (start, end, rot) in zip(got, ref):
            if t_end is None:          # the nominal clock at the run's ends: (k + 1) dt either way
                assert g.start == pytest.approx(start, rel=1e-15) and g.end == pytest.approx(end, rel=1e-15)
            else:
                assert (g.start, g.end) == (start, end)
            np.testing.assert_allclose(g.rotation_s, rot, rtol=0, atol=1e-12)


def test_encoder_alone_finds_a_turn_the_gyro_misses():
    rng = np.random.default_rng(3)
    dth, enc = _record(rng)
    quiet = dth.copy()
    quiet[:, 2] = 7.3e-7                     # the gyro sees nothing: the encoder must
    assert detect_turns(quiet, 0.01) == []
    assert len(detect_turns(quiet, 0.01, encoder=enc)) == 3


def _moments_reference(x, ranges, lengths):
    """The former noise moments: per range the centred cumulative sum, np.diff(n=2) at every L."""
    ms = np.zeros((len(lengths), 3))
    cnt = np.zeros(len(lengths))
    for a, b in ranges:
        cs = np.zeros((b - a + 1, 3))
        np.cumsum(x[a:b] - x[a:b].mean(axis=0), axis=0, out=cs[1:])
        for i, L in enumerate(lengths):
            m = (b - a) // L
            if m < 3:
                continue
            d = np.diff(cs[0:m * L + 1:L], n=2, axis=0)
            ms[i] += np.sum(d * d, axis=0)
            cnt[i] += m - 1
    return ms, cnt


def test_block_pass_equals_the_reference_sums_and_moments():
    rng = np.random.default_rng(11)
    n = 50_000
    x = 1e-5 + 1e-7 * rng.standard_normal((n, 3)) + 1e-9 * np.cumsum(rng.standard_normal((n, 3)), axis=0)
    # blocks of unequal and equal lengths, noise blocks and others, groups of more than _GROUP
    edges = np.unique(np.concatenate([[0, n], np.arange(0, n, 3000), [1234, 20001, 20002, 45555]]))
    starts, counts = edges[:-1], np.diff(edges)
    noise = counts > 100
    lengths = [L for L in NOISE_LENGTHS if L <= 2000]
    sums, (ms, cnt) = block_pass(x, starts, counts, noise, lengths)
    ref_sums = np.array([x[a:a + c].sum(axis=0) for a, c in zip(starts, counts)])
    np.testing.assert_allclose(sums, ref_sums, rtol=1e-13, atol=0)
    ranges = [(int(a), int(a + c)) for a, c, s in zip(starts, counts, noise) if s]
    ref_ms, ref_cnt = _moments_reference(x, ranges, lengths)
    np.testing.assert_array_equal(cnt, ref_cnt)
    np.testing.assert_allclose(ms, ref_ms, rtol=1e-12, atol=0)
    # the public entry point with ranges forms the same moments
    s2, _, table = noise_from_block_lengths(x, ranges, 0.15)          # L dt <= 300 s: L <= 2000
    assert table["count"] == ref_cnt[ref_cnt > 0].tolist()


def test_quantum_detection_equals_the_candidate_by_candidate_loop():
    rng = np.random.default_rng(5)
    q = 4.8e-6
    pulses = np.round(rng.normal(30.0, 3.0, (40_000, 3)))
    for x in (pulses * q, pulses * q + 1e-9 * rng.standard_normal((40_000, 3)), 3 * q * np.ones((40_000, 3))):
        got = detect_quantum(x)
        ref = np.zeros(3)
        for c in range(3):
            v = np.abs(x[::max(1, len(x) // 200_000), c])
            nz = v[v > 0]
            m = float(nz.min())
            for d in range(1, 257):
                if _is_lattice(nz[:2000], m / d) and _is_lattice(nz, m / d):
                    ref[c] = m / d
                    break
        np.testing.assert_array_equal(got, ref)
    assert detect_quantum(pulses * q)[0] == pytest.approx(q, rel=1e-9)


def test_dense_leverages_equal_the_solve():
    rng = np.random.default_rng(2)
    nrow, ncol, m = 400, 60, 240
    r = np.repeat(np.arange(nrow), 6)
    c = rng.integers(0, ncol, r.size)                 # duplicates in a row are summed, as in a sparse matrix
    v = rng.standard_normal(r.size)
    J = np.zeros((nrow, ncol))
    np.add.at(J, (r, c), v)
    H = J.T @ J
    ref = np.einsum("ij,ji->i", J[:m], np.linalg.solve(H, J[:m].T))
    got = _dense_leverages(_Rows(r, c, v), ncol, m)
    np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12)


def _dataset(tmp_path, n=5000):
    rng = np.random.default_rng(1)
    d = ImuData(1e-6 * rng.standard_normal((n, 3)), 1e-3 * rng.standard_normal((n, 3)), None, None, None, 100.0,
                {"site": {"lat": 0.8, "lon": 0.2, "alt": 10.0}, "date": "2023-01-01", "truth": {"q_ns0": [1.0, 0, 0, 0]}})
    p = tmp_path / "d.npz"
    write_dataset(p, d)
    return p, d


@pytest.mark.parametrize("forked", [False, True])
def test_verified_mapping_reads_the_same_and_refuses_corruption(tmp_path, monkeypatch, forked):
    """Also with the verifying pass in a forked process beside a call (``alongside``, as the
    fit command imports GTSAM meanwhile): the same arrays, the same refusals."""
    import functools
    from rins_cal import dataset as D
    calls = []
    if forked:
        monkeypatch.setattr(D, "_FORK_BYTES", 0)
        read_dataset = functools.partial(D.read_dataset, alongside=lambda: calls.append(1))
    else:
        read_dataset = D.read_dataset
    p, d = _dataset(tmp_path)
    got = read_dataset(p, mmap=True, verify=True)
    np.testing.assert_array_equal(got.dtheta, d.dtheta)
    np.testing.assert_array_equal(got.dv, d.dv)
    assert not hasattr(got.dtheta, "_rins_member")          # verified now: no second check when streamed
    with zipfile.ZipFile(p) as zf:
        off = zf.getinfo("dv.npy").header_offset
    raw = bytearray(p.read_bytes())
    raw[off + 400 + 8 * 3 * 1234] ^= 0x01
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(raw))
    with pytest.raises(DatasetError, match="dv.*CRC-32"):
        read_dataset(bad, mmap=True, verify=True)
    nan = ImuData(d.dtheta.copy(), d.dv, None, None, None, 100.0, d.meta)
    nan.dtheta[4321, 1] = np.nan
    pn = tmp_path / "nan.npz"
    write_dataset(pn, nan)
    with pytest.raises(InputError, match="NaN or infinite values .first at sample 4321"):
        read_dataset(pn, mmap=True, verify=True)
    assert len(calls) == (3 if forked else 0)


def test_forked_triad_and_turn_search_give_the_same_fit(monkeypatch):
    """From FORK_SAMPLES samples the accelerometer triad and the turn search run in forked
    processes: the fit is the same to the last bit as all in this process."""
    from pathlib import Path
    from rins_cal.fit import estimate as E
    from rins_cal.fit import stats as S
    ds = Path(__file__).resolve().parents[1] / "datasets" / "cal-dwell-zyy-coil-1hz.npz"
    data = read_dataset(ds, members=("t_stamp", "encoder", "temperature"), mmap=True, verify=True)
    monkeypatch.setattr(S, "FORK_SAMPLES", 10 ** 12)
    here = E.fit(data)
    monkeypatch.setattr(S, "FORK_SAMPLES", 0)
    forked = E.fit(data)
    assert np.array_equal(here.estimate, forked.estimate) and np.array_equal(here.cov, forked.cov)
    assert here.noise == forked.noise and here.segmentation == forked.segmentation
