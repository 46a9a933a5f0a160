"""The engine store of the budget cache (rins_cal.budget.EngineStore): what a linear engine
computes from the scenario alone is read back by the next command bit for bit, without
computing it again; a damaged entry is recomputed; the store never changes a number."""
import numpy as np
import pytest

from rins_cal import budget as B
from rins_cal import units
from rins_cal.linear import LinearEngine
from rins_cal.linear import process as P
from rins_cal.scenario import load_scenario

SOURCES = ["gyro_random_walk", "gyro_bias_instability", "gyro_quantisation", "geomagnetic", "all"]
KW = dict(sources=SOURCES, runs=6, runs_per_task=3)


@pytest.fixture(scope="module")
def short():
    return load_scenario("realistic-rlg").with_(duration=4 * units.HOUR)


@pytest.fixture(scope="module")
def ref(short):
    B._ENGINES.clear()
    return B.run_budget(short, **KW)          # no cache: every engine quantity computed here


def _same(a, b):
    for r0, r1 in zip(a.rows, b.rows):
        assert np.array_equal(r0.run_trms, r1.run_trms), r0.name
        assert r0.trms_mc == r1.trms_mc and r0.trms_cov == r1.trms_cov, r0.name
        assert np.array_equal(r0.curves.sigma_n, r1.curves.sigma_n), r0.name
        assert np.array_equal(r0.curves.std_e, r1.curves.std_e), r0.name


def _no_discretisation(monkeypatch):
    def refuse(*a, **k):
        raise AssertionError("recomputed although stored")
    monkeypatch.setattr(LinearEngine, "_plan", refuse)
    monkeypatch.setattr(P.ProcessModel, "_step", refuse)


def test_store_is_read_back_bit_for_bit_without_recomputing(short, ref, tmp_path, monkeypatch):
    cache = B.ResultCache(tmp_path / "rows")
    B._ENGINES.clear()
    first = B.run_budget(short, cache=cache, **KW)
    _same(ref, first)
    stored = sorted(p.name for p in cache.engines.rglob("*.npy"))
    assert any(n.startswith("sensitivity-") for n in stored)
    assert any(n.startswith("noise-covariance-") for n in stored)
    assert any(n.startswith("process-") for n in stored)
    B._ENGINES.clear()                        # a new command: a new process has no engines
    with monkeypatch.context() as m:
        _no_discretisation(m)
        again = B.run_budget(short, cache=cache, **KW)
    _same(ref, again)
    B._ENGINES.clear()


def test_damaged_or_foreign_entries_are_recomputed(short, ref, tmp_path):
    cache = B.ResultCache(tmp_path / "rows")
    B._ENGINES.clear()
    B.run_budget(short, cache=cache, **KW)
    (h,) = cache.engines.rglob("sensitivity-*.H.npy")
    h.write_bytes(h.read_bytes()[:1000])      # truncated
    for p in cache.engines.rglob("noise-covariance-*.p.npy"):
        np.save(p, np.zeros((3, 7, 7)))       # the wrong shape
    B._ENGINES.clear()
    _same(ref, B.run_budget(short, cache=cache, **KW))
    assert np.load(h).shape[1:] == (2, 45)    # rewritten whole
    B._ENGINES.clear()


def test_store_folders_are_pruned(tmp_path):
    root = tmp_path / "engines"
    for i in range(9):
        (root / f"e{i}").mkdir(parents=True)
    assert B.EngineStore.prune(root, keep=6) == 3 and len(list(root.iterdir())) == 6


def test_noise_stream_is_the_simulators():
    from rins_cal.linear.engine import NOISE_STREAM
    from rins_cal.simulate import NOISE_STREAM as SIM
    assert NOISE_STREAM == SIM


def test_threads_filling_one_store_at_once(short, ref, tmp_path, monkeypatch):
    """Two threads computing and writing the same entries (the thread pool on an empty
    store) leave whole entries, which the next command reads back bit for bit."""
    from rins_cal.parallel import TaskRunner
    cache = B.ResultCache(tmp_path / "rows")
    B._ENGINES.clear()
    with TaskRunner("local", 2) as tr:
        _same(ref, B.run_budget(short, cache=cache, runner=tr, **KW))
    B._ENGINES.clear()
    with monkeypatch.context() as m:
        _no_discretisation(m)
        _same(ref, B.run_budget(short, cache=cache, **KW))
    B._ENGINES.clear()
