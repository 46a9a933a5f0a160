"""The IMU data record (:class:`ImuData`): increments, optional channels, truth and meta.

Apart from :mod:`rins_cal.simulate` (which re-exports it) so that reading a dataset
(:mod:`rins_cal.dataset`) imports neither the simulator nor numba."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["ImuData"]


@dataclass
class ImuData:
    """IMU increments and the truth that goes with them.

    ``dtheta`` ``(n, 3)`` rad and ``dv`` ``(n, 3)`` m/s over each sample interval;
    ``q_ns`` ``(n, 4)`` true IMU attitude at the end of each interval (scalar first);
    ``label`` ``(n,)`` stop attitude index of the interval (0 = A, ...; -1 while turning,
    or for an interval that spans a segment boundary); ``turn`` ``(n,)`` turn number.
    ``meta`` is the self-description written with the data (see :mod:`rins_cal.dataset`).

    Optional channels of a real (or realistically simulated) log, ``None`` when absent:
    ``t_stamp`` ``(n,)`` s, the time stamp of the end of each interval (jittered, with
    gaps where samples were dropped); ``encoder`` ``(n, 2)`` rad, the gimbal (outer,
    inner) encoder angles at the end of each interval; ``temperature`` ``(n,)`` K.
    """

    dtheta: np.ndarray
    dv: np.ndarray
    q_ns: np.ndarray
    label: np.ndarray
    turn: np.ndarray
    rate_hz: float
    meta: dict = field(default_factory=dict)
    t_stamp: np.ndarray | None = None
    encoder: np.ndarray | None = None
    temperature: np.ndarray | None = None

    @property
    def n(self) -> int:
        return len(self.dtheta)

    @property
    def dt(self) -> float:
        return 1.0 / self.rate_hz

    @property
    def time(self) -> np.ndarray:
        """End time of each interval, s: the time stamps where the log has them, else
        the nominal ``(k + 1) / rate_hz``."""
        if self.t_stamp is not None:
            return self.t_stamp
        return (np.arange(self.n) + 1.0) / self.rate_hz

    @property
    def q_ns0(self) -> np.ndarray:
        return np.array(self.meta["truth"]["q_ns0"], dtype=float)
