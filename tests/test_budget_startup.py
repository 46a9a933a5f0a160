"""What a fresh ``rins-cal budget`` pays before its work (issue 13): on a stored engine it
imports neither numba nor scipy, reads every stored entry back instead of recomputing it,
and samples the white noise with numpy (:mod:`rins_cal.linear.recursion`), equal to the
compiled sequential recursion to round-off and independent of how runs are grouped."""
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from rins_cal import budget as B
from rins_cal import units
from rins_cal.linear import LinearEngine, _kernels
from rins_cal.linear.recursion import MAX_STRETCHES, noise_recursion, stretches
from rins_cal.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def steps():
    sc = load_scenario("jo2023").with_(duration=3 * units.HOUR)
    eng = LinearEngine(sc)
    st = eng._noise_steps(sc.errors.gyro_arw, 1e-4)
    return st["phi"], st["sqrt_qd"], eng._out_step


def _sequential(phi, sq, step, z):
    x = np.empty((z.shape[0], z.shape[1] + 1, z.shape[2]))
    _kernels.noise_paths(phi, sq, step, z, x)
    return x


@pytest.mark.parametrize("n", [1, 7, 16, 17, 180])
def test_noise_recursion_equals_the_sequential_kernel(steps, n):
    phi, sq, step = steps
    z = np.random.default_rng(n).standard_normal((3, n, phi.shape[1]))
    want = _sequential(phi, sq, step[:n], z)
    got = noise_recursion(phi, sq, step[:n], z)
    assert got.shape == want.shape and np.all(got[:, 0] == 0)
    assert np.max(np.abs(got - want)) <= 1e-12 * np.max(np.abs(want))


def test_noise_recursion_over_stretches_of_unequal_steps(steps):
    """Several step lengths (an output grid whose last interval is shorter, or a custom one)."""
    phi, sq, step = steps
    phi2 = np.concatenate([phi, phi @ phi, phi @ phi @ phi])
    sq2 = np.concatenate([sq, 1.5 * sq, 0.5 * sq])
    s = np.zeros(180, dtype=np.int64)
    s[40:43], s[100:101], s[170:] = 1, 2, 1
    assert len(stretches(s)) == 6 <= MAX_STRETCHES
    z = np.random.default_rng(1).standard_normal((2, 180, phi.shape[1]))
    want = _sequential(phi2, sq2, s, z)
    assert np.max(np.abs(noise_recursion(phi2, sq2, s, z) - want)) <= 1e-12 * np.max(np.abs(want))


def test_a_runs_noise_does_not_depend_on_its_group(steps):
    phi, sq, step = steps
    z = np.random.default_rng(2).standard_normal((5, 180, phi.shape[1]))
    together = noise_recursion(phi, sq, step, z)
    for r in range(5):
        assert np.array_equal(noise_recursion(phi, sq, step, z[r:r + 1])[0], together[r])
    assert np.array_equal(noise_recursion(phi, sq, step, z[1:4]), together[1:4])


def test_store_keeps_a_scalar_a_scalar(tmp_path):
    """A 0-d entry (a noise covariance's total) read back 0-d: stored 1-d, its shape check
    failed and every command recomputed it (and loaded a compiled kernel for it)."""
    st = B.EngineStore(tmp_path / "e")
    st.save("x", {"total": np.array(2.5), "v": np.arange(3.0)})
    got = st.load("x")
    assert got["total"].shape == () and float(got["total"]) == 2.5 and got["v"].shape == (3,)


def test_fresh_budget_on_a_stored_engine_needs_no_numba_nor_scipy(tmp_path):
    """The second command on a scenario reads its engine from the store: no matrix
    exponential (scipy.linalg), no compiled kernel (numba), whatever the scheduler; the
    first computed them and agrees with it to the last bit."""
    code = ("import sys; from rins_cal.cli import main; rc = main(sys.argv[1:]); "
            "print('MODULES', 'numba' in sys.modules, 'scipy' in sys.modules); sys.exit(rc)")
    env = dict(os.environ, PYTHONPATH=str(ROOT), XDG_CACHE_HOME=str(tmp_path / "cache"))
    outs = []
    for k, sched in enumerate(["sync", "sync", "fork"]):
        out = tmp_path / f"b{k}.json"
        r = subprocess.run([sys.executable, "-c", code, "budget", "--hours", "6", "--runs", "4", "--json", str(out),
                            "--quiet", "--scheduler", sched], env=env, capture_output=True, text=True)
        assert r.returncode == 0, r.stderr
        mods = [line for line in r.stdout.splitlines() if line.startswith("MODULES")]
        outs.append((mods, out.read_text()))
    assert outs[0][0] == ["MODULES True True"]          # the first run computes the engine
    assert outs[1][0] == outs[2][0] == ["MODULES False False"]
    rows = [__import__("json").loads(t)["rows"] for _, t in outs]
    for key in ("trms_mc_nm", "trms_cov_nm", "trms_mc_stderr_nm"):
        assert [r[key] for r in rows[0]] == [r[key] for r in rows[1]] == [r[key] for r in rows[2]]
