"""The simulator's output pool (rins_cal.buffers): memory is handed out again only when no
array anywhere still shows it; the simulator's data do not depend on the pool."""
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from rins_cal.buffers import ENV, POOL, BufferPool


def _pool(**kw):
    return BufferPool(**{"max_bytes": 64 << 20, "min_bytes": 1, **kw})


MAKERS = {"slice": lambda a: a[:10], "reshape": lambda a: a.reshape(-1), "transpose": lambda a: a.T,
          "dtype view": lambda a: a.view(np.int64), "memoryview": memoryview, "row": lambda a: np.asarray(a)[5],
          "ImuData": lambda a: __import__("rins_cal.imudata", fromlist=["ImuData"]).ImuData(
              a, a, np.zeros((1000, 4)), np.zeros(1000, np.int8), np.zeros(1000, np.int16), 100.0, {})}


@pytest.mark.parametrize("kind", sorted(MAKERS))
def test_reused_only_when_nothing_shows_the_memory(kind):
    p = _pool()
    a = p.empty((1000, 3))
    a[:] = 1.0
    ref = a.copy()
    holder = MAKERS[kind](a)
    del a
    b = p.empty((1000, 3))                      # the first block is shown by the holder: a new one
    b[:] = 2.0
    assert p.reused == 0 and p.made == 2
    shown = np.asarray(holder.dtheta if kind == "ImuData" else holder)
    assert not np.shares_memory(shown, b)
    expected = ref if kind == "ImuData" else np.asarray(MAKERS[kind](ref))
    assert np.array_equal(shown, expected)           # the numbers the holder shows are intact
    del b                                       # its block idle: the next request takes it
    c = p.empty((1000, 3))
    assert p.reused == 1 and not np.shares_memory(shown, c)
    del holder, shown, c
    p.empty((1000, 3)), p.empty((1000, 3))      # now both blocks are idle: both handed out again
    assert p.reused == 3 and p.made == 2


def test_exact_size_dtype_and_shape():
    p = _pool()
    a = p.empty(4096, dtype=np.int16)
    assert a.shape == (4096,) and a.dtype == np.int16 and a.flags.c_contiguous
    del a
    b = p.empty((1024, 2), dtype=np.float32)          # the same bytes, another type: the same block
    assert p.reused == 1 and b.shape == (1024, 2) and b.dtype == np.float32
    c = p.empty((1000, 3))                            # another size: a new block
    assert p.made == 2
    del b, c


def test_bounded_and_off():
    p = _pool(max_bytes=3 << 20)
    held = [p.empty(1 << 20, dtype=np.uint8) for _ in range(5)]       # in use: beyond the bound, forgotten
    assert sum(b.nbytes for b in p.blocks) <= 3 << 20
    del held
    assert p.idle_bytes() <= 3 << 20
    big = p.empty(4 << 20, dtype=np.uint8)                            # larger than the bound: plain
    assert big.base is None or big.base.nbytes == big.nbytes and not any(big.base is b for b in p.blocks)
    p.release()
    assert p.blocks == [] and p.idle_bytes() == 0
    off = BufferPool(max_bytes=0)
    x = off.empty((10, 3))
    assert x.base is None and off.blocks == []
    small = _pool(min_bytes=1 << 20).empty(100)
    assert small.base is None


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["take", "drop", "view"]), st.integers(0, 7), st.sampled_from([1, 2, 3])),
                min_size=1, max_size=40))
def test_never_hands_out_memory_in_use(ops):
    """Property: after any sequence of requests, drops and views, no array handed out shares
    memory with an array still held, and every held array keeps the numbers written into it."""
    p = _pool(max_bytes=1 << 16)
    held = []                                   # (array, the value written into it)
    for k, (op, i, size) in enumerate(ops):
        if op == "take" or not held:
            a = p.empty((size * 128,))
            assert not any(np.shares_memory(a, h) for h, _ in held)
            a[:] = k
            held.append((a, k))
        elif op == "drop":
            held.pop(i % len(held))
        else:                                   # keep a slice of one, drop the original
            a, val = held.pop(i % len(held))
            held.append((a[1:-1], val))
        for h, val in held:
            assert np.all(h == val)


def test_simulate_same_data_and_earlier_results_untouched():
    from rins_cal import units
    from rins_cal.scenario import load_scenario
    from rins_cal.simulate import simulate
    from rins_cal.timing import Timing
    from rins_cal.turntable import Turntable

    sc = load_scenario("jo2023")
    kw = dict(duration=1800.0, timing=Timing(jitter=0.2e-3, drop_rate=1e-4),
              turntable=Turntable(encoder=True, encoder_resolution=0.36 * units.ARCSEC))
    names = ("dtheta", "dv", "q_ns", "label", "turn", "t_stamp", "encoder")
    was = POOL.enabled
    try:
        POOL.enabled = False
        fresh = simulate(sc, run=1, **kw)
        POOL.enabled = True
        first = simulate(sc, run=1, **kw)
        keep = {k: getattr(first, k).copy() for k in names}
        second = simulate(sc, run=2, **kw)         # while the first is held: other memory
        for k in names:
            assert np.array_equal(getattr(first, k), keep[k])
            assert np.array_equal(getattr(first, k), getattr(fresh, k))
            assert not np.shares_memory(getattr(first, k), getattr(second, k))
        reused = POOL.reused
        del first, second
        again = simulate(sc, run=1, **kw)          # into the dropped results' memory
        assert POOL.reused > reused
        for k in names:
            assert np.array_equal(getattr(again, k), keep[k])
    finally:
        POOL.enabled = was


@pytest.mark.parametrize("value", ["abc", "-1", "nan", "inf"])
def test_bad_environment_value_is_an_input_error(value, tmp_path):
    env = {**os.environ, ENV: value}
    r = subprocess.run([sys.executable, "-m", "rins_cal.cli", "simulate", "--hours", "0.01", "-o",
                        str(tmp_path / "x.npz")], capture_output=True, text=True, env=env)
    assert r.returncode == 2, r.stderr
    assert ENV in r.stderr and "fix:" in r.stderr and "Traceback" not in r.stderr
    assert not (tmp_path / "x.npz").exists()
