"""The moored ship's wave motion in the fine alignment: lever arm and wave states.

On a swaying base the IMU's true velocity is not zero but

    v_imu = v_c(t) + mat_ns ((w_ns_s - w_bs_s) x l_s),      l_s = mat_sb l_b,

the wave velocity of the motion centre plus the lever-arm velocity of the rolling. The
filter handles both explicitly instead of hiding them in a large white measurement
noise:

* **lever arm**: computed every block from the measured rate, the base part
  ``(dtheta_k - dtheta_g,k) / dt - mat_sn w_in`` of the last two samples extrapolated
  to the block end (``1.5 w_k - 0.5 w_(k-1)``: the mean rate of a sample lags by half a
  sample, which at 5 deg, 8 s and a 4 m lever arm is 1 mm/s) and the known gimbal
  rate removed; it is subtracted from the measurement, and because the computed
  attitude projects it, the measurement sees the attitude error through
  ``phi x v_L`` (H_phi = -[v_L x]); the gyro noise it carries,
  ``sqrt(1.5^2 + 0.5^2) ARW |l| / sqrt(dt)``, is added to R;
* **wave velocity of the motion centre**: three damped oscillators (one per ENU axis),
  states (d, v) with ``d' = v``, ``v' = -w0^2 d - 2 zeta w0 v + n``, whose stationary
  velocity variance ``q / (4 zeta w0)`` is the wave's: a second-order model of the
  wave spectrum (its peak frequency w0 and width zeta from the motion description).
  These states are not errors: they are not fed back or reset. At the start the
  computed velocity is the lever-arm velocity alone, so the velocity error is minus the
  initial wave velocity: the prior correlates them exactly.

The measurement is then ``z = v_c - v_L,est = dv + v_wave - [v_L x] phi + noise``.

**Mooring-position measurement** (``align(..., measurement="position")``), the
alternative: the mooring point is where the motion centre swings about, so the IMU is at
``d_wave + mat_ns l_s`` from it. The strapdown integrates its computed displacement
``p_c = Int v_c dt`` from the computed lever-arm position at the start, and

    z = p_c - mat_ns_c l_s = dp + d_wave - [p_L x] phi + noise,     dp' = dv,

with the wave model's displacement states ``d`` (the same oscillators, whose ``d' = v``
is the motion centre's kinematics, not an added noise) and three position-error states
``dp``. Over a block of length T, with the navigation block's ``G1 = Int_0^T e^{A s} ds``
and ``G2 = Int_0^T G1``: ``dp(T) = dp(0) + G1_v x_nav(0) + (G2 B_0 / T + B_1 - B_0 T / 2)_v p``
(the rows of dv; the parameters' coupling to the same first order in |A| T as the
velocity's, :mod:`alignment.model`), and the white-noise covariance of (phi, dv, dp) by a
van Loan exponential of the nine-state system (:func:`position_noise`; a bias random
walk's share of dp is left out). The computed lever-arm position carries no gyro noise,
so R is the mooring point's own sigma. The prior correlates dp(0) with the wave
displacement (-1) and with the attitude error through the lever arm.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm

__all__ = ["WaveModel", "wave_model_from_motion", "wave_transition", "position_noise"]


@dataclass(frozen=True)
class WaveModel:
    """Per ENU axis: peak angular frequency ``omega0`` (3,) rad/s, damping ``zeta`` (3,),
    stationary velocity sigma ``sigma_v`` (3,) m/s of the motion centre; ``lever_b``
    (3,) m the IMU from the motion centre in b."""

    omega0: np.ndarray
    zeta: np.ndarray
    sigma_v: np.ndarray
    lever_b: np.ndarray

    @property
    def n_states(self) -> int:
        return 6

    def prior(self) -> np.ndarray:
        """Stationary covariance of (d, v) per axis: var(d) = sigma_v^2 / w0^2."""
        sv = np.maximum(self.sigma_v, 1e-6)
        return np.diag(np.concatenate([(sv / self.omega0) ** 2, sv ** 2]))

    def continuous(self):
        """(F, Qc) of the six wave states, order (d_E, d_N, d_U, v_E, v_N, v_U)."""
        f = np.zeros((6, 6))
        f[0:3, 3:6] = np.eye(3)
        f[3:6, 0:3] = -np.diag(self.omega0 ** 2)
        f[3:6, 3:6] = -np.diag(2.0 * self.zeta * self.omega0)
        q = np.zeros((6, 6))
        sv = np.maximum(self.sigma_v, 1e-6)
        q[3:6, 3:6] = np.diag(4.0 * self.zeta * self.omega0 * sv ** 2)
        return f, q


def _van_loan(f: np.ndarray, q: np.ndarray, T: float):
    """Phi = e^{F T} and Qd = Int_0^T e^{F s} Q e^{F^T s} ds by one exponential (van Loan)."""
    n = f.shape[0]
    m = np.zeros((2 * n, 2 * n))
    m[:n, :n] = -f * T
    m[:n, n:] = q * T
    m[n:, n:] = f.T * T
    e = expm(m)
    phi = e[n:, n:].T
    qd = phi @ e[:n, n:]
    return phi, 0.5 * (qd + qd.T)


def wave_transition(model: WaveModel, T: float):
    """Phi and Qd of the wave states over ``T`` s (van Loan)."""
    return _van_loan(*model.continuous(), T)


def position_noise(a_nav: np.ndarray, gyro_arw: float, accel_vrw: float, T: float) -> np.ndarray:
    """Qd (9, 9) of (phi, dv, dp) over ``T`` s from white gyro and accelerometer noise:
    van Loan of ``[[A, 0], [E_v, 0]]`` (``dp' = dv``) with density diag(ARW^2, VRW^2, 0)."""
    f = np.zeros((9, 9))
    f[0:6, 0:6] = a_nav
    f[6:9, 3:6] = np.eye(3)
    q = np.diag([gyro_arw ** 2] * 3 + [accel_vrw ** 2] * 3 + [0.0] * 3)
    return _van_loan(f, q, T)[1]


def wave_model_from_motion(motion, heading: float | None = None) -> WaveModel:
    """The second-order wave model of a :class:`rins_cal.moored.MooredMotion`: per axis,
    the velocity variance of the centre's sinusoids (surge and sway turned by the mean
    heading into E and N, heave up), ``omega0`` their velocity-variance-weighted mean
    frequency, ``zeta`` half their relative spread (at least 0.05: a narrow line)."""
    c = motion.mean
    h = math.atan2(c[0, 1], c[1, 1]) if heading is None else heading
    # sway along the mean right axis, surge along forward: E = cos h sway + sin h surge, N = -sin h sway + cos h surge
    comps = {0: [], 1: [], 2: []}
    for name, wts in (("sway", (math.cos(h), -math.sin(h))), ("surge", (math.sin(h), math.cos(h)))):
        w = motion.channels[name]
        for a, om in zip(w.amp, w.omega):
            for ax in (0, 1):
                if wts[ax] != 0.0:
                    comps[ax].append(((a * om * wts[ax]) ** 2 / 2.0, om))
    w = motion.channels["heave"]
    comps[2] = [((a * om) ** 2 / 2.0, om) for a, om in zip(w.amp, w.omega)]
    om0, zeta, sig = np.zeros(3), np.zeros(3), np.zeros(3)
    all_om = np.concatenate([motion.channels[k].omega for k in motion.channels if len(motion.channels[k].omega)]
                            or [np.array([2 * math.pi / 8.0])])
    for ax in range(3):
        if comps[ax]:
            var = np.array([v for v, _ in comps[ax]])
            om = np.array([o for _, o in comps[ax]])
            tot = var.sum()
            if tot > 0:
                mean = (var * om).sum() / tot
                spread = math.sqrt((var * (om - mean) ** 2).sum() / tot)
                om0[ax], zeta[ax], sig[ax] = mean, max(0.05, 0.5 * spread / mean), math.sqrt(tot)
                continue
        om0[ax], zeta[ax], sig[ax] = float(np.mean(all_om)), 0.3, 0.0
    return WaveModel(om0, zeta, sig, np.asarray(motion.lever_b, dtype=float).copy())
