"""The C reference of the strapdown benchmark (``benchmarks/strapdown_c.py``) is a line-by-line
translation of today's numba kernel: it must compile and end in the kernel's state, to the
last bit with the kernel's arithmetic (no floating-point contraction), to round-off with the
compiler's FMA contraction. A kernel change the translator cannot follow fails here, not
first in ``benchmarks/run_all.sh``."""
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))


@pytest.mark.skipif(not (shutil.which("cc") or shutil.which("gcc") or shutil.which("clang")),
                    reason="no C compiler")
def test_c_reference_compiles_and_ends_in_the_kernels_state():
    import bench_strapdown
    from rins_cal.scenario import load_scenario
    from rins_cal.simulate import simulate

    data = simulate(load_scenario("jo2023"), duration=120.0)
    ref = bench_strapdown.c_reference(data, 1)
    assert ref["c"][1] == (0.0, 0.0, 0.0, 0.0), ref["c"][1]          # the same operations, the same bits
    dq, dvel, dpos, dacc = ref["c_fma"][1]
    assert dq < 1e-12 and dvel < 1e-9 and dpos < 1e-12 and dacc < 1e-9, (dq, dvel, dpos, dacc)
    assert np.isfinite([dq, dvel, dpos, dacc]).all()
