"""The encoder's count by multiplication (rins_cal.turntable.encoder_count) is the division's
``floor(v / resolution + 0.5)`` modulo N to the bit, also next to every rounding boundary and
for angles many turns away."""
import math

import numpy as np
import pytest

from rins_cal.turntable import encoder_count


def _by_division(v, resolution, counts):
    """The former arithmetic, in Python floats: count, wrapped to (-N/2, N/2]."""
    cnt = math.floor(v / resolution + 0.5)
    if cnt < 0 or cnt >= counts:
        cnt -= counts * math.floor(cnt / counts)
    if cnt > 0.5 * counts:
        cnt -= counts
    return cnt


@pytest.mark.parametrize("counts", [2 ** 22, 3_600_000, 1000, 7])
def test_count_is_the_divisions_next_to_every_boundary(counts):
    res = 2 * math.pi / counts
    inv = 1.0 / res
    rng = np.random.default_rng(counts)
    k = rng.integers(-3 * counts, 3 * counts, 400)
    # angles at the rounding boundaries (k + 1/2) res, up to 3 units in the last place either side
    vals = []
    for e in (k + 0.5) * res:
        lo = hi = float(e)
        vals.append(lo)
        for _ in range(3):
            lo, hi = float(np.nextafter(lo, -np.inf)), float(np.nextafter(hi, np.inf))
            vals += [lo, hi]
    vals += list(rng.uniform(-4 * math.pi, 4 * math.pi, 2000)) + [0.0, -0.0, math.pi, -math.pi, 1e3, -1e3]
    got = [encoder_count(float(v), res, inv, counts) for v in vals]
    want = [_by_division(float(v), res, counts) for v in vals]
    assert got == want
    assert all(-counts / 2 < c <= counts / 2 for c in got)
