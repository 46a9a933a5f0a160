"""rins_cal.pcg: the inlined PCG64 draws are numpy's Generator's numbers to the bit, normals
(ziggurat: the wedge rejections and the tail beyond r included) and uniforms, and leave the
stream where numpy would."""
import numpy as np
import pytest

from rins_cal import pcg
from rins_cal.jit import numba
from rins_cal.sensors import run_rng

pytestmark = pytest.mark.skipif(not pcg.INLINED, reason="numba without its numpy-compatible ziggurat tables")


@numba.njit(cache=True)
def _fill(src, normal, out, n):
    pcg.fill(src, normal, out, n)


def _generators(seed, stream):
    return run_rng(seed, 0, stream), run_rng(seed, 0, stream)


@pytest.mark.parametrize("seed,stream", [(0, 0), (7, 3), (2023, 11)])
def test_normals_are_numpys_to_the_bit(seed, stream):
    ref, mine = _generators(seed, stream)
    st = pcg.stream(mine)
    n = 1_000_000
    out = np.empty(n)
    for k0 in range(0, n, 4096):          # in blocks, the state carried between calls as in a kernel
        m = min(4096, n - k0)
        _fill(st, True, out[k0:k0 + m], m)
    expect = ref.standard_normal(n)
    assert np.array_equal(out, expect)
    # the branches off the fast path were taken: the tail beyond the last layer, r = 3.654...
    assert np.abs(expect).max() > pcg.ziggurat_nor_r
    pcg.store(st, mine)
    assert mine.bit_generator.state == ref.bit_generator.state
    assert mine.standard_normal() == ref.standard_normal()


def test_uniforms_are_numpys_to_the_bit_and_mix_with_normals():
    ref, mine = _generators(5, 2)
    st = pcg.stream(mine)
    a = np.empty(1000)
    b = np.empty(777)
    _fill(st, False, a, 1000)
    _fill(st, True, b, 777)
    assert np.array_equal(a, ref.random(1000))
    assert np.array_equal(b, ref.standard_normal(777))
    pcg.store(st, mine)
    assert mine.random() == ref.random()


def test_generator_path_gives_the_same_numbers():
    """A kernel given the Generator itself (not its state) draws numpy's own numbers."""
    ref, mine = _generators(9, 1)
    out = np.empty(5000)
    _fill(mine, True, out, 5000)
    assert np.array_equal(out, ref.standard_normal(5000))
    assert mine.bit_generator.state == ref.bit_generator.state


def test_other_bit_generators_are_passed_through():
    g = np.random.Generator(np.random.Philox(3))
    assert pcg.stream(g) is g
    out = np.empty(10)
    _fill(pcg.stream(g), True, out, 10)
    assert np.array_equal(out, np.random.Generator(np.random.Philox(3)).standard_normal(10))
    pcg.store(g, g)                          # nothing to hand back


def test_a_fresh_stream_does_not_change_the_generator():
    g = run_rng(1, 0, 0)
    before = g.bit_generator.state
    st = pcg.stream(g)
    _fill(st, True, np.empty(100), 100)
    assert g.bit_generator.state == before    # only store() hands the state back
