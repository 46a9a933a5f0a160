"""numpy's PCG64 draws inlined in the kernels: the same numbers, without a call per draw.

Every random stream of the simulator is a ``numpy.random.Generator`` on a ``PCG64`` bit
generator (:func:`rins_cal.sensors.run_rng`). A numba kernel that draws from the Generator
itself (``rng.standard_normal()``) calls numpy's C ``next_uint64`` through a function pointer
for every number, and the 128-bit state makes a round trip through memory each time: about
12 ns a normal on this class of machine, a quarter of the realistic simulator's time.

Here the kernel takes the stream's state as four 64-bit words instead (:func:`stream`:
``[state_hi, state_lo, inc_hi, inc_lo]``, read from the documented
``bit_generator.state``), keeps it in registers through a block of draws, and writes it back
to the array at the end of the block (:func:`store` hands it back to the Generator). The
step and output are PCG64's (O'Neill's PCG XSL RR 128/64, as numpy's ``PCG64``):

    s <- s * 0x2360ed051fc65da44385df649fccf645 + inc  (mod 2^128)
    x <- rotr64(hi(s) xor lo(s), hi(s) >> 58)

a double is ``(x >> 11) 2^-53`` (numpy's ``next_double``), and a standard normal is numpy's
256-layer ziggurat on those numbers (``random_standard_normal``; its tables as numba's own
numpy-compatible implementation holds them). The numbers and the final state are numpy's to
the bit (``tests/test_pcg.py`` compares long streams, rejection and tail branches included).

:func:`fill` draws a block from either: a state array (inlined) or a Generator (numpy's own
calls), so every kernel accepts both and gives the same data.
"""
from __future__ import annotations

import numpy as np
from llvmlite import ir
from numba import types
from numba.core.extending import intrinsic, overload

from .jit import numba

try:                        # numba's numpy-compatible ziggurat tables (numpy's ziggurat_constants.h)
    from numba.np.random._constants import fi_double, ki_double, wi_double, ziggurat_nor_inv_r, ziggurat_nor_r
    INLINED = True
except ImportError:         # pragma: no cover - another numba layout: kernels then draw from the Generators
    INLINED = False

__all__ = ["INLINED", "stream", "store", "fill", "MULTIPLIER", "DRAW_BLOCK"]

#: samples whose draws a kernel takes in one go before their arithmetic (a draw in a loop with
#: many live numbers spills them all: the draws in bulk, then the loop without calls)
DRAW_BLOCK = 256

#: PCG64's 128-bit LCG multiplier (PCG_DEFAULT_MULTIPLIER_128)
MULTIPLIER = (2549297995355413924 << 64) + 4865540595714422341
_M64 = (1 << 64) - 1


def stream(rng: np.random.Generator):
    """The state array of ``rng`` for the kernels (module docstring), or ``rng`` itself where
    its bit generator is not PCG64 (or the inlined draws are unavailable): the kernels then
    call the Generator, with the same numbers."""
    bg = rng.bit_generator
    if not INLINED or type(bg) is not np.random.PCG64:
        return rng
    s = bg.state["state"]
    return np.array([s["state"] >> 64, s["state"] & _M64, s["inc"] >> 64, s["inc"] & _M64], dtype=np.uint64)


def store(st, rng: np.random.Generator) -> None:
    """Hand the state array ``st`` (of :func:`stream`) back to ``rng``: its next numbers are
    those after the kernels' draws. Nothing to do where ``st`` is the Generator."""
    if st is rng:
        return
    state = rng.bit_generator.state
    state["state"] = {"state": (int(st[0]) << 64) | int(st[1]), "inc": (int(st[2]) << 64) | int(st[3])}
    rng.bit_generator.state = state


@intrinsic
def _step(typingctx, s_hi, s_lo, i_hi, i_lo):
    """PCG64's state step in 128-bit integer arithmetic: (hi, lo) of s * MULTIPLIER + inc."""
    sig = types.UniTuple(types.uint64, 2)(types.uint64, types.uint64, types.uint64, types.uint64)

    def codegen(context, builder, signature, args):
        i128 = ir.IntType(128)
        sh, sl, ih, il = (builder.zext(a, i128) for a in args)
        c64 = ir.Constant(i128, 64)
        s = builder.or_(builder.shl(sh, c64), sl)
        inc = builder.or_(builder.shl(ih, c64), il)
        s = builder.add(builder.mul(s, ir.Constant(i128, MULTIPLIER)), inc)
        hi = builder.trunc(builder.lshr(s, c64), ir.IntType(64))
        lo = builder.trunc(s, ir.IntType(64))
        return context.make_tuple(builder, signature.return_type, (hi, lo))

    return sig, codegen


_U1 = np.uint64(1)
_U8 = np.uint64(8)
_U11 = np.uint64(11)
_U58 = np.uint64(58)
_U63 = np.uint64(63)
_U64 = np.uint64(64)
_UFF = np.uint64(0xFF)
_MANT = np.uint64(0x000FFFFFFFFFFFFF)
_TO_DOUBLE = 1.0 / 9007199254740992.0


@numba.njit(cache=True, nogil=True, inline="always")
def _output(hi, lo):
    """PCG64's XSL RR output of the stepped state."""
    x = hi ^ lo
    rot = hi >> _U58
    return (x >> rot) | (x << ((_U64 - rot) & _U63))


@numba.njit(cache=True, nogil=True, inline="always")
def _uniform(sh, sl, ih, il):
    """One double on [0, 1) (numpy's ``next_double``: the top 53 bits of the next output)
    from the state (sh, sl) of increment (ih, il): returns (u, sh, sl)."""
    sh, sl = _step(sh, sl, ih, il)
    return (_output(sh, sl) >> _U11) * _TO_DOUBLE, sh, sl


@numba.njit(cache=True, nogil=True, inline="always")
def _normal(sh, sl, ih, il):
    """One standard normal of numpy's ziggurat (``random_standard_normal``) from the state
    (sh, sl) of increment (ih, il): returns (normal, sh, sl)."""
    while True:
        sh, sl = _step(sh, sl, ih, il)
        r = _output(sh, sl)
        idx = r & _UFF
        r >>= _U8
        rabs = (r >> _U1) & _MANT
        x = rabs * wi_double[idx]
        if r & _U1:
            x = -x
        if rabs < ki_double[idx]:
            return x, sh, sl
        if idx == 0:
            while True:                    # the tail beyond r
                u1, sh, sl = _uniform(sh, sl, ih, il)
                u2, sh, sl = _uniform(sh, sl, ih, il)
                xx = -ziggurat_nor_inv_r * np.log1p(-u1)
                yy = -np.log1p(-u2)
                if yy + yy > xx * xx:
                    if (rabs >> _U8) & _U1:
                        return -(ziggurat_nor_r + xx), sh, sl
                    return ziggurat_nor_r + xx, sh, sl
        else:
            u, sh, sl = _uniform(sh, sl, ih, il)
            if (fi_double[idx - 1] - fi_double[idx]) * u + fi_double[idx] < np.exp(-0.5 * x * x):
                return x, sh, sl


def fill(src, normal, out, n):
    """``out[:n]`` = the next ``n`` numbers of the stream ``src`` (a state array of
    :func:`stream`, or a Generator), in order: standard normals (``normal``) or uniforms on
    [0, 1) (numpy's ``random()``). Compiled kernels only (an overload)."""
    raise TypeError("rins_cal.pcg.fill is for compiled kernels")


@overload(fill, jit_options={"nogil": True})
def _fill(src, normal, out, n):
    if isinstance(src, types.Array):
        def impl(src, normal, out, n):
            sh, sl, ih, il = src[0], src[1], src[2], src[3]
            if normal:
                for i in range(n):
                    x, sh, sl = _normal(sh, sl, ih, il)
                    out[i] = x
            else:
                for i in range(n):
                    u, sh, sl = _uniform(sh, sl, ih, il)
                    out[i] = u
            src[0] = sh
            src[1] = sl
        return impl
    if isinstance(src, types.NumPyRandomGeneratorType):
        def impl(src, normal, out, n):
            if normal:
                for i in range(n):
                    out[i] = src.standard_normal()
            else:
                for i in range(n):
                    out[i] = src.random()
        return impl
    return None
