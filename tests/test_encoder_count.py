"""The encoder's count (rins_cal.turntable.encoder_kernel: the division ``floor(v / resolution +
0.5)`` modulo N in a vectorised loop, the wrap in [0, N) by one formula) is the plain
arithmetic's to the bit, also next to every rounding boundary and for angles many turns away."""
import math

import numpy as np
import pytest

from rins_cal.pcg import stream
from rins_cal.turntable import encoder_kernel


def _by_division(v, resolution, counts):
    """The plain arithmetic, in Python floats: count, wrapped to (-N/2, N/2]."""
    cnt = math.floor(v / resolution + 0.5)
    if cnt < 0 or cnt >= counts:
        cnt -= counts * math.floor(cnt / counts)
    if cnt > 0.5 * counts:
        cnt -= counts
    return cnt


@pytest.mark.parametrize("counts", [2 ** 22, 3_600_000, 1000, 7])
def test_count_is_the_divisions_next_to_every_boundary(counts):
    res = 2 * math.pi / counts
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
    cnt = [_by_division(float(v), res, counts) for v in vals]
    assert _readings(vals, res, counts).tolist() == [c * res for c in cnt]
    assert all(-counts / 2 < c <= counts / 2 for c in cnt)


def _readings(vals, res, counts):
    """The kernel's readings of angles ``vals``: a single stop at gimbal angles 0, each angle
    the outer channel's offset (so the angle read is the value itself), no noise."""
    one = np.zeros(1)
    i1 = np.zeros(1, dtype=np.int64)
    out = np.empty((1, 2))
    st = stream(np.random.default_rng(0))
    got = []
    for v in vals:
        encoder_kernel(0, 0.01, one, np.zeros((1, 2)), np.full(1, -1, dtype=np.int8), np.ones(1), np.full(1, -1),
                       i1, i1, one, np.zeros((1, 4)), one, one, one, np.array([float(v), 0.0]), 0.0, st, res,
                       counts, out, np.zeros(1, dtype=np.int64))
        got.append(out[0, 0])
    return np.array(got)
