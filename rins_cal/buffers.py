"""Memory the simulator's outputs reuse across a run of simulations.

A Monte Carlo loop simulates, uses and drops one realisation after another, each some 100
bytes a sample (2 h at 100 Hz: 77 MB). Fresh memory costs the kernel's zeroing of every
page at its first touch (about 3.7 GB/s on the project's machine), and two threads of one
process that fault pages at the same time slow each other down (measured: 64 MB each, 22 ms
alone, 35-90 ms each at once). :class:`BufferPool` hands out arrays whose memory a dropped
result held before, so a loop pays the zeroing once: the realistic simulation of
``benchmarks/bench_simulate.py`` (case (a)) runs 1.10-1.18 times as fast (``docs/instrument.md``).

**Reuse only of memory nobody references.** The pool keeps each block (a ``uint8`` array)
it handed out; every array made from a block (the views :meth:`BufferPool.empty` returns,
and any slice, reshape or view a user makes of them) refers to the block itself: numpy
keeps the owner of the memory as every view's ``base``. A block is handed out again only
when the pool's own references are the only ones left (CPython's reference count, read
under a lock): no array anywhere still shows its memory, so no number a user holds can
change. A block is matched by its exact size (a loop's runs have the same length).

**Bounded.** The pool keeps blocks of :data:`MAX_BYTES` in all, in use or idle (idle
ones let go first, the oldest first; a block in use that no longer fits is simply the
user's, freed when dropped); larger requests and arrays under :data:`MIN_BYTES` are plain
``np.empty``. After a loop the process keeps at most that much memory for the next run.
``RINS_CAL_BUFFER_POOL_MB`` sets the bound (``0``: no pool, every array fresh);
:func:`release` lets every idle block go. On a Python without the global interpreter lock
(free-threaded builds) the pool is off: its reference test needs the lock.
"""
from __future__ import annotations

import os
import sys
import threading

import numpy as np

__all__ = ["BufferPool", "POOL", "release", "ENV", "MAX_BYTES", "MIN_BYTES"]

#: the environment variable of the pool's bound, in MiB
ENV = "RINS_CAL_BUFFER_POOL_MB"
#: the bytes of the blocks the pool keeps, in use or idle, by default (256 MiB: the outputs of
#: 2.5 h at 100 Hz with every channel, or 4 h of the paper's)
DEFAULT_BYTES = 256 << 20


def _env_bytes() -> tuple[int, str | None]:
    """(bound in bytes, None) from :data:`ENV`, or (0, what is wrong) for a value that is not
    a finite number of MiB >= 0."""
    text = os.environ.get(ENV)
    if text is None or not text.strip():
        return DEFAULT_BYTES, None
    try:
        mb = float(text)
    except ValueError:
        mb = float("nan")
    if not (mb >= 0.0 and mb < float("inf")):
        return 0, f"{ENV}={text!r} is not a number of MiB >= 0"
    return int(mb * (1 << 20)), None


MAX_BYTES, _ENV_ERROR = _env_bytes()
#: arrays smaller than this are plain ``np.empty`` (their zeroing is a few pages)
MIN_BYTES = 1 << 20


def _count(blocks: list, i: int) -> int:
    """The references to ``blocks[i]`` as this call sees them: the list's, this call's own, and
    any array anywhere that shows the block's memory."""
    return sys.getrefcount(blocks[i])


def _gil() -> bool:
    check = getattr(sys, "_is_gil_enabled", None)
    return True if check is None else bool(check())


class BufferPool:
    """Arrays backed by blocks of memory that dropped arrays held before (module docstring).

    ``empty(shape, dtype)`` is ``np.empty``'s contract (contents undefined, C order); the
    array's ``base`` is the pool's block."""

    def __init__(self, max_bytes: int = MAX_BYTES, min_bytes: int = MIN_BYTES, error: str | None = None):
        self.max_bytes = int(max_bytes)
        #: a bad :data:`ENV` value: the first request raises it (the CLI's exit status 2)
        self.error = error
        self.min_bytes = int(min_bytes)
        self.blocks: list[np.ndarray] = []
        self.lock = threading.Lock()
        self.enabled = self.max_bytes > 0 and _gil()
        # the references to a block nobody else holds, counted as every test below counts them
        self._own = _count([np.empty(1, np.uint8)], 0)
        #: blocks handed out again, blocks made (for tests and benchmarks)
        self.reused = 0
        self.made = 0

    def _idle(self, i: int) -> bool:
        """Whether no array anywhere shows the memory of block ``i`` (under :attr:`lock`)."""
        return _count(self.blocks, i) <= self._own

    def empty(self, shape, dtype=float) -> np.ndarray:
        if self.error is not None:
            from .config import InputError

            raise InputError(self.error, key=ENV, fix=f"set {ENV} to the MiB of output memory the simulator may keep "
                                                        f"for its next run (default {DEFAULT_BYTES >> 20}; 0: none), "
                                                        "or unset it")
        dtype = np.dtype(dtype)
        shape = (shape,) if np.isscalar(shape) else tuple(int(s) for s in shape)
        nbytes = int(np.prod(shape, dtype=np.int64)) * dtype.itemsize
        if not self.enabled or nbytes < self.min_bytes or nbytes > self.max_bytes:
            return np.empty(shape, dtype)
        with self.lock:
            found = next((i for i in range(len(self.blocks))
                          if self.blocks[i].nbytes == nbytes and self._idle(i)), -1)
            if found < 0:
                self._make_room(nbytes)
                block = np.empty(nbytes, np.uint8)
                self.made += 1
            else:                              # the most recently used last: let the oldest go first
                block = self.blocks.pop(found)
                self.reused += 1
            self.blocks.append(block)
            return block.view(dtype).reshape(shape)

    def _make_room(self, nbytes: int) -> None:
        """Let idle blocks go, oldest first, until the idle ones and a new block of ``nbytes``
        fit in :attr:`max_bytes` (blocks in use count too: they become idle when dropped)."""
        total = sum(b.nbytes for b in self.blocks) + nbytes
        i = 0
        while total > self.max_bytes and i < len(self.blocks):
            if self._idle(i):
                total -= self.blocks.pop(i).nbytes
            else:
                i += 1
        # blocks in use are the users' (they leave the pool's list, so dropping them frees them)
        while total > self.max_bytes and self.blocks:
            total -= self.blocks.pop(0).nbytes

    def idle_bytes(self) -> int:
        with self.lock:
            return sum(self.blocks[i].nbytes for i in range(len(self.blocks)) if self._idle(i))

    def release(self) -> None:
        """Let every idle block go (blocks in use stay the users'; the pool forgets them too)."""
        with self.lock:
            self.blocks.clear()


#: the simulator's pool
POOL = BufferPool(error=_ENV_ERROR)


def release() -> None:
    """Free the memory the simulator keeps for its next outputs (:data:`POOL`)."""
    POOL.release()
