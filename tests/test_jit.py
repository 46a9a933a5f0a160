"""rins_cal.jit: numba's first compile without scipy.linalg's package import (issue 13, the
fresh ``rins-cal navigate``), numba's BLAS and LAPACK still working, and a later
``import scipy.linalg`` as usual."""
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

_FRESH = r"""
import sys
import numpy as np
from rins_cal.navigate import navigate
from rins_cal.scenario import load_scenario
from rins_cal.simulate import simulate
res = navigate(simulate(load_scenario("jo2023"), duration=120.0))    # the kernels' first dispatch
print("after navigate:", "scipy.linalg" in sys.modules, np.isfinite(res.trms))
from rins_cal.jit import numba

@numba.njit                                      # not cached: compiled here, BLAS and LAPACK called
def products(a, b):
    return np.dot(a, b), np.linalg.solve(a, b)

a = np.random.default_rng(4).standard_normal((5, 5)) + 5 * np.eye(5)
b = np.random.default_rng(5).standard_normal((5, 3))
x, y = products(a, b)
print("blas lapack:", np.allclose(x, a @ b, rtol=1e-13), np.allclose(a @ y, b, rtol=1e-12))
import scipy.linalg
from scipy.linalg import expm
print("bound:", scipy.linalg.cython_blas is sys.modules["scipy.linalg.cython_blas"],
      scipy.linalg.cython_lapack is sys.modules["scipy.linalg.cython_lapack"],
      np.allclose(expm(np.diag([0.0, np.log(2.0)])), np.diag([1.0, 2.0])))
"""


def test_first_compile_imports_no_scipy_linalg_and_blas_still_works():
    out = subprocess.run([sys.executable, "-c", _FRESH], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, check=True).stdout
    assert "after navigate: False True" in out, out
    assert "blas lapack: True True" in out, out
    assert "bound: True True True" in out, out


def test_nothing_done_where_scipy_linalg_is_imported():
    import scipy.linalg  # noqa: F401
    from rins_cal import jit

    before = list(sys.meta_path)
    assert jit.preload_blas() is False
    assert sys.meta_path == before


@pytest.mark.parametrize("name", ["cython_blas", "cython_lapack"])
def test_preloaded_module_is_scipys_extension(name):
    code = (f"import sys; import rins_cal.jit; m = sys.modules['scipy.linalg.{name}']; "
            "print(m.__name__, m.__file__.endswith(('.so', '.pyd')), hasattr(m, '__pyx_capi__'))")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, check=True).stdout.split()
    assert out == [f"scipy.linalg.{name}", "True", "True"]


def test_navigate_imports_no_simulator():
    """A fresh ``rins-cal navigate`` reads and navigates a dataset without the simulator's modules."""
    code = ("import sys; import rins_cal.cli.navigate, rins_cal.navigate; "
            "print(sorted(m for m in ('rins_cal.simulate', 'rins_cal.kinematics', 'rins_cal.processes', 'scipy.linalg')"
            " if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], env=dict(os.environ, PYTHONPATH=str(ROOT)),
                         capture_output=True, text=True, check=True).stdout.strip()
    assert out == "[]"


_LIGHT = r"""
import hashlib, sys
import numpy as np
from rins_cal.navigate import navigate
from rins_cal.scenario import load_scenario
from rins_cal.simulate import simulate
d = simulate(load_scenario("jo2023"), duration=300.0)                 # cached kernels loaded
res = navigate(d)
h = hashlib.sha256(d.dtheta.tobytes() + d.dv.tobytes() + res.pos_err.tobytes()).hexdigest()[:16]
print("loaded:", "numba.np.polynomial.polynomial_functions" in sys.modules, h, repr(res.trms))
from rins_cal.jit import numba

@numba.njit                                      # not cached: compiled here, after the light loads
def total(a):
    s = 0.0
    for v in a.ravel():
        s += v
    return s, np.dot(a[:3, :3], a[:3, :3])[0, 0]

s, p = total(np.arange(12.0).reshape(4, 3))
print("compiled:", "numba.np.polynomial.polynomial_functions" in sys.modules, s, p)
"""


def test_cached_kernels_load_without_the_registries_and_give_the_same_numbers():
    """rins_cal.jit.light_cache_loads: a fresh process loads the cached kernels without numba's
    registries (numba.np.polynomial, which only the refresh imports, not imported), with the same numbers as the full refresh
    (RINS_CAL_NUMBA_LIGHT_LOAD=0); a compile afterwards refreshes them and works."""
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    light = subprocess.run([sys.executable, "-c", _LIGHT], env=env, capture_output=True, text=True,
                           check=True).stdout.splitlines()
    full = subprocess.run([sys.executable, "-c", _LIGHT], env=dict(env, RINS_CAL_NUMBA_LIGHT_LOAD="0"),
                          capture_output=True, text=True, check=True).stdout.splitlines()
    assert light[0].startswith("loaded: False ") and full[0].startswith("loaded: True "), (light, full)
    assert light[0].split()[2:] == full[0].split()[2:]                  # the same bits
    assert light[1] == full[1] == "compiled: True 66.0 15.0"
