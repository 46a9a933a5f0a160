"""The sampled white-noise recursion of the linear engine in numpy, without numba.

``x[r, 0] = 0``, ``x[r, i + 1] = phi[k] x[r, i] + sq[k] z[r, i]`` with ``k = step[i]``: the
noise states at the output nodes of each Monte Carlo run (:meth:`LinearEngine._noise_paths`).
Sequential in ``i``, but linear and, over a stretch of equal steps (all of them on a uniform
output grid), time-invariant, so it is computed in blocks of ``L`` steps:

* inside a block, from a zero start, ``X = Z K^T`` with the block lower-triangular
  Toeplitz ``K[j, i] = phi^(j-i) sq`` (``i <= j``): one matrix product over all the blocks;
* the block start states ``c`` obey ``c[b + 1] = phi^L c[b] + X[b, L - 1]``, again a linear
  recursion with one matrix, summed by doubling (``log2`` of the number of blocks products,
  ``s[d:] += s[:-d] phi^(L d)``);
* ``x = X + c phi^(j + 1)^T`` puts each block's start back.

So a run costs a few matrix products instead of a compiled loop: the budget with the
engine store warm calls no compiled kernel, and a fresh ``rins-cal budget`` does not load
numba (about 1 s of import and set-up on the project's 2-core machine, issue 13). Equal to
the sequential recursion to round-off (1e-13 relative, ``tests/test_linear.py``). Each run is
computed with the same array shapes whatever the number of runs in the call (numpy's stacked
``matmul`` multiplies run by run), so a run's numbers do not depend on how runs are grouped
(tested). Stretches of unequal steps are taken one after another; more than
:data:`MAX_STRETCHES` of them (an irregular output grid) are left to the compiled kernel.
"""
from __future__ import annotations

import numpy as np

__all__ = ["noise_recursion", "stretches", "MAX_STRETCHES"]

_L = 16                 # steps per block (a 112 x 112 Toeplitz block for the 7 states)
MAX_STRETCHES = 16      # beyond: the compiled sequential kernel is faster
_MAPS: dict = {}        # (phi, sq, L) bytes -> _block_maps (a few per engine)


def stretches(step: np.ndarray) -> list[tuple[int, int]]:
    """``(start, stop)`` of the maximal stretches of equal ``step``."""
    n = len(step)
    if n == 0:
        return []
    cuts = (np.flatnonzero(np.diff(step)) + 1).tolist()
    return list(zip([0] + cuts, cuts + [n]))


def _block_maps(phi: np.ndarray, sq: np.ndarray, L: int):
    """(K^T, G^T, phi^L) of a block of ``L`` steps (kept: the same for every call of an engine)."""
    key = (phi.tobytes(), sq.tobytes(), phi.shape, L)
    hit = _MAPS.get(key)
    if hit is None:
        if len(_MAPS) > 64:
            _MAPS.clear()
        hit = _MAPS[key] = _build_maps(np.asarray(phi, dtype=float), np.asarray(sq, dtype=float), L)
    return hit


def _build_maps(phi: np.ndarray, sq: np.ndarray, L: int):
    ns = phi.shape[0]
    pw = [np.eye(ns)]
    for _ in range(L):
        pw.append(phi @ pw[-1])
    ps = [p @ sq for p in pw[:L]]
    k = np.zeros((L * ns, L * ns))
    for j in range(L):
        for i in range(j + 1):
            k[j * ns:(j + 1) * ns, i * ns:(i + 1) * ns] = ps[j - i]
    g = np.concatenate(pw[1:], axis=0)            # (L ns, ns): phi^(j+1), j = 0 .. L-1
    return k.T.copy(), g.T.copy(), pw[L]


def _scan(u: np.ndarray, a: np.ndarray) -> np.ndarray:
    """``s[:, j] = sum_{i <= j} a^(j-i) u[:, i]`` for ``u`` (runs, n, ns), by doubling."""
    s = u.copy()
    d, ad = 1, a.T.copy()
    while d < s.shape[1]:
        s[:, d:] += s[:, :-d] @ ad          # the right side is evaluated before the update
        ad = ad @ ad
        d *= 2
    return s


def noise_recursion(phi: np.ndarray, sq: np.ndarray, step: np.ndarray, z: np.ndarray) -> np.ndarray:
    """``x`` (runs, n + 1, ns) of ``x[:, 0] = 0``, ``x[:, i+1] = phi[step[i]] x[:, i] +
    sq[step[i]] z[:, i]`` for ``z`` (runs, n, ns), ``phi``, ``sq`` (k, ns, ns)."""
    r, n, ns = z.shape
    x = np.empty((r, n + 1, ns))
    x[:, 0] = 0.0
    c = np.zeros((r, 1, ns))                      # the state at the start of the stretch
    for a, b in stretches(step):
        k = int(step[a])
        L = min(_L, b - a)
        kt, gt, pl = _block_maps(phi[k], sq[k], L)
        nb, rem = divmod(b - a, L)
        out = x[:, a + 1:b + 1]
        if nb:
            y = z[:, a:a + nb * L].reshape(r, nb, L * ns) @ kt       # each block from a zero start
            u = y[:, :, -ns:].copy()                                 # its end state
            u[:, :1] += c @ pl.T
            ends = _scan(u, pl)                                      # true end states of the blocks
            starts = np.concatenate([c, ends[:, :-1]], axis=1)
            y += starts @ gt
            out[:, :nb * L] = y.reshape(r, nb * L, ns)
            c = ends[:, -1:]
        if rem:
            q = rem * ns
            y = z[:, a + nb * L:b].reshape(r, 1, q) @ kt[:q, :q] + c @ gt[:, :q]
            out[:, nb * L:] = y.reshape(r, rem, ns)
            c = y[:, :, -ns:]
    return x
