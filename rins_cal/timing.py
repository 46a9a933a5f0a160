"""Sample timing of a real log: time stamps with jitter, dropped samples.

The IMU samples on its own clock: the increments cover the nominal intervals
``[k dt, (k+1) dt]``. The host stamps each record with the end time of its interval plus a
jitter, uniform over a width ``jitter`` (peak to peak, so an RMS of ``jitter / sqrt(12)``);
``jitter < dt`` keeps the stamps strictly increasing. A record is lost with probability
``drop_rate`` independently of the others (the gaps between losses are drawn as geometric
numbers, so the draw costs one number per loss); a lost record takes its increments with it
and leaves a gap of ``dt`` in the time stamps.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .jit import numba
from .pcg import DRAW_BLOCK, fill

__all__ = ["Timing", "TimingState"]


@dataclass(frozen=True)
class Timing:
    """``jitter`` s (peak-to-peak width of the uniform stamp error), ``drop_rate`` in [0, 1)."""

    jitter: float = 0.0
    drop_rate: float = 0.0

    def __post_init__(self):
        if not (math.isfinite(self.jitter) and self.jitter >= 0):
            raise ValueError(f"timing jitter must be finite and >= 0, got {self.jitter}")
        if not (math.isfinite(self.drop_rate) and 0 <= self.drop_rate < 1):
            raise ValueError(f"dropped-sample rate must be in [0, 1), got {self.drop_rate}")

    @property
    def active(self) -> bool:
        return self.jitter > 0 or self.drop_rate > 0

    def check(self, dt: float):
        """``ValueError`` if the jitter is not below the sample interval ``dt``."""
        if self.jitter >= dt:
            raise ValueError(f"time-stamp jitter {self.jitter:g} s is not below the sample interval {dt:g} s "
                             "(stamps could run backwards)")

    def to_dict(self) -> dict:
        return {"jitter": self.jitter, "drop_rate": self.drop_rate, "jitter_distribution": "uniform, peak to peak",
                "stamp": "end of the sample interval"}


class TimingState:
    """Draws time stamps and losses chunk by chunk from two streams (independent of the chunk)."""

    def __init__(self, timing: Timing, dt: float, rng_jitter, rng_drop: np.random.Generator):
        """``rng_jitter``: a Generator, or its state array (:func:`rins_cal.pcg.stream`) for the
        compiled stamps; ``rng_drop``: a Generator (numpy draws the gaps)."""
        self.timing = timing
        self.dt = dt
        self.rng_jitter = rng_jitter
        self.rng_drop = rng_drop
        self.next_drop = self._gap() - 1 if timing.drop_rate > 0 else -1
        self.n_dropped = 0

    def _gap(self) -> int:
        return int(self.rng_drop.geometric(self.timing.drop_rate))

    def chunk(self, k0: int, m: int):
        """(time stamps (m,), kept mask (m,) or None) of samples k0 .. k0+m-1."""
        t = np.empty(m)
        keep = np.ones(m, dtype=bool) if self.timing.drop_rate > 0 else None
        self.chunk_into(k0, t, keep)
        return t, keep

    def losses(self, n: int) -> np.ndarray:
        """Every lost sample below ``n`` (sorted sample numbers), drawn up front: the same
        numbers as :meth:`chunk_into` finds chunk by chunk (one geometric gap per loss, in
        order; the stream serves nothing else). Counts them in ``n_dropped``."""
        out = []
        while self.next_drop < n:
            gaps = self.rng_drop.geometric(self.timing.drop_rate, size=max(16, int(1.2 * (n - self.next_drop)
                                                                                 * self.timing.drop_rate)))
            at = self.next_drop + np.concatenate([[0], np.cumsum(gaps)])
            out.append(at[:-1])
            self.next_drop = int(at[-1])
        drops = np.concatenate(out).astype(np.int64) if out else np.zeros(0, dtype=np.int64)
        drops = drops[drops < n]
        self.n_dropped += len(drops)
        return drops

    def chunk_into(self, k0: int, t_out: np.ndarray, keep_out: np.ndarray | None):
        """The same into ``t_out`` ``(m,)`` and ``keep_out`` (``(m,)``, set to False where a
        sample is lost; left alone without losses)."""
        m = len(t_out)
        _stamps(k0, self.dt, self.timing.jitter, self.rng_jitter, t_out)
        if self.timing.drop_rate > 0:
            while self.next_drop < k0 + m:
                keep_out[self.next_drop - k0] = False
                self.n_dropped += 1
                self.next_drop += self._gap()


@numba.njit(cache=True, nogil=True)
def _stamps(k0, dt, jitter, rng, out):
    """``(k0 + j + 1) dt`` plus ``jitter (u - 0.5)``, u of ``rng.random()`` (numpy's numbers,
    one a sample; none drawn without jitter). ``rng``: a Generator or its state array
    (:func:`rins_cal.pcg.stream`), drawn :data:`rins_cal.pcg.DRAW_BLOCK` at a time."""
    u = np.zeros(DRAW_BLOCK)
    m = out.shape[0]
    for j0 in range(0, m, DRAW_BLOCK):
        nb = min(DRAW_BLOCK, m - j0)
        if jitter > 0.0:
            fill(rng, False, u, nb)
        for jj in range(nb):
            t = (k0 + j0 + jj + 1.0) * dt
            if jitter > 0.0:
                t += jitter * (u[jj] - 0.5)
            out[j0 + jj] = t
