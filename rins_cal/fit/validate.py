"""Validation of the calibration: consistency, efficiency and accuracy, as markdown tables.

``python -m rins_cal.fit.validate [--runs 100] [--rate 0.5]`` regenerates the numbers of
``docs/calibration.md``; the tests call the same functions with fewer runs.

* consistency — over many simulated datasets (errors drawn from the data-sheet table, one
  noise stream each), the normalised estimation error squared (NEES) of each estimated block
  averages its dimension, and each parameter leaves its 3-sigma band rarely;
* efficiency — the reported sigmas against the Cramer-Rao bound of :mod:`rins_cal.fit.crb`
  (Fisher information of the raw samples through the simulator: a separate code path);
* accuracy — with the paper's magnitudes, the per-attitude biases and the magnetic
  sensitivity against 10 % of the thermal-gradient and magnetic magnitudes.

Datasets are simulated at a low rate: the fit only uses block sums, whose statistics do not
depend on the rate for white noise of a given density (the 100 Hz benchmark checks speed).
"""
from __future__ import annotations

import argparse
import math
import time
from dataclasses import dataclass, replace

import numpy as np

from .. import units
from ..procedure import load_procedure, simulate_procedure
from ..scenario import load_scenario
from ..sensors import to_vector
from .crb import cramer_rao
from .estimate import FitOptions, fit

__all__ = ["validation_scenario", "consistency", "efficiency", "accuracy", "Consistency"]

#: accelerometer noise added to the paper's table for the statistical checks (the paper
#: gives none; a noise-free sensor makes its NEES degenerate): 0.003 m/s/sqrt(h), ~5 ug/sqrt(Hz)
VALIDATION_VRW = 0.003 * units.M_PER_S_PER_SQRT_H


def validation_scenario(rate_hz: float = 0.5, *, vrw: float = VALIDATION_VRW):
    sc = load_scenario("jo2023").with_(rate_hz=rate_hz)
    return sc.with_(errors=replace(sc.errors, accel_vrw=vrw))


@dataclass
class Consistency:
    runs: int
    nees: dict            # block -> (mean NEES, dimension)
    exceed: dict          # parameter -> fraction of runs beyond 3 sigma
    tau_z: list           # (T_hat - T) / sigma_T where T_th was estimated
    tau_held: int
    seconds: float


def _blocks(res, theta):
    a = np.linalg.pinv(res.E) @ theta
    err = res.estimate - a
    P = res.est_cov
    out = {}
    for term in sorted(set(n.split(".")[0] for n in res.names)):
        idx = [i for i, n in enumerate(res.names) if n.startswith(term + ".")]
        e = err[idx]
        out[term] = (float(e @ np.linalg.solve(P[np.ix_(idx, idx)], e)), len(idx))
    # per-attitude biases: one row per distinct gravity direction (attitudes with the same
    # direction share the steady bias)
    seen = {}
    for row in res.attitude_bias:
        seen.setdefault(tuple(np.round(row["u_s"], 6)), row)
    L = np.vstack([np.asarray(r["L"]) for r in seen.values()])
    eb = L @ res.E @ res.estimate - L @ theta
    Pb = L @ res.E @ P @ res.E.T @ L.T
    # opposite gravity directions share b_g: the table has the rank of (b_g, G_th columns)
    w, v = np.linalg.eigh(Pb)
    keep = w > 1e-9 * w.max()
    proj = v[:, keep].T @ eb
    out["attitude_bias"] = (float(np.sum(proj ** 2 / w[keep])), int(keep.sum()))
    return out, err / res.sigma


def _consistency_over(runs: int, one_run) -> Consistency:
    """NEES per block, |z| > 3 rates and T_th z-scores over ``runs`` fits; ``one_run(run)``
    returns ``(fit result, true error realisation)``."""
    acc, zs, names, tau_z, held = {}, [], None, [], 0
    t0 = time.perf_counter()
    for run in range(runs):
        res, e = one_run(run)
        names = names or res.names
        blocks, z = _blocks(res, to_vector(e))
        for k, v in blocks.items():
            acc.setdefault(k, []).append(v)
        zs.append(z)
        if res.tau_estimated:
            tau_z.append((res.tau - e.thermal_tau) / res.tau_sigma)
        else:
            held += 1
    zs = np.array(zs)
    nees = {k: (float(np.mean([x for x, _ in v])), v[0][1]) for k, v in acc.items()}
    exceed = dict(zip(names, (np.abs(zs) > 3).mean(axis=0).tolist()))
    return Consistency(runs, nees, exceed, tau_z, held, time.perf_counter() - t0)


def consistency(procedure: str = "dwell-zyy-coil", runs: int = 100, *, rate_hz: float = 0.5,
                model: str = "default", seed: int | None = None) -> Consistency:
    sc = validation_scenario(rate_hz)
    if seed is not None:
        sc = sc.with_(seed=seed)
    proc = load_procedure(procedure)
    field_n = sc.field_n()

    def one_run(run):
        d = simulate_procedure(sc, proc, run=run, field_n=field_n)
        return fit(d, model, prior=sc.errors), sc.errors.draw(sc.seed, run)

    return _consistency_over(runs, one_run)


#: the realistic instrument of issue 8 as far as the simulator has it (sensor processes):
#: bias instability 0.002 deg/h Gauss-Markov with 1 h correlation, 1 arcsec gyro quantum,
#: 20 ug/sqrt(Hz) accelerometer noise, accelerometer instability 3 ug / 1 h
REALISTIC = {"gyro_bi_sigma": 0.002 * units.DEG_PER_H, "gyro_bi_tau": units.HOUR, "gyro_quantum": units.ARCSEC,
             "accel_vrw": 20.0 * units.UG, "accel_bi_sigma": 3.0 * units.UG, "accel_bi_tau": units.HOUR}


#: the base wobble of the issue's realistic instrument: a Gauss-Markov rotation of the base
#: (1 arcsec, 10 min correlation) about each base axis, and the turntable: 6 deg/s turns with
#: 1 s ramps (6 deg/s^2), time stamps with 0.3-sample jitter and 1e-5 dropped samples
WOBBLE = (1.0 * units.ARCSEC, 600.0)
RAMP_ACCEL = math.radians(6.0)


def realistic_scenario(rate_hz: float = 10.0, *, ramps: bool = True, timing: bool = True, jerk: float = 0.0):
    """The validation scenario on a realistic turntable (ramped or jerk-limited turns) with a
    time-stamp channel (jitter, dropped samples)."""
    from ..instrument import Instrument
    from ..timing import Timing
    from ..turntable import Turntable
    sc = validation_scenario(rate_hz)
    tt = Turntable(accel=RAMP_ACCEL, jerk=jerk) if ramps else None
    tm = Timing(jitter=0.3 / rate_hz, drop_rate=1e-5) if timing else None
    return sc.with_(instrument=Instrument(turntable=tt, timing=tm))


def add_base_wobble(data, sigma: float, tau: float, quantum: float, seed: int):
    """The data of a base that wobbles (Gauss-Markov rotation ``delta`` of the base, per base
    axis, drawn per sample: the gyros see ``mat_sb d(delta)``, the accelerometers the tilted
    gravity ``mat_sb (f_b x delta) dt``), then the gyro increments counted in ``quantum`` with
    the remainder carried (the pulse count is of the motion the gyro sees)."""
    from ..processes import quantise
    from ..rotation import quat_to_mat
    rng = np.random.default_rng([seed, 4711])
    n, dt = data.n, data.dt
    dth, dv = data.dtheta.copy(), data.dv.copy()
    if sigma > 0:
        phi = math.exp(-dt / tau)
        drive = sigma * math.sqrt(1.0 - phi * phi) * rng.standard_normal((n, 3))
        drive[0] = sigma * rng.standard_normal(3)
        delta = np.empty((n, 3))
        acc = np.zeros(3)
        for k in range(n):                       # a first-order recursion, sample by sample
            acc = phi * acc + drive[k]
            delta[k] = acc
        mat_nb = np.asarray(data.meta["truth"]["mat_nb"], dtype=float)
        mat_sb = np.transpose(quat_to_mat(data.q_ns), (0, 2, 1)) @ mat_nb
        f_b = mat_nb.T @ np.array([0.0, 0.0, float(data.meta["truth"]["g"])])
        step = np.diff(delta, axis=0, prepend=delta[:1])
        dth += np.einsum("kij,kj->ki", mat_sb, step)
        dv += np.einsum("kij,kj->ki", mat_sb, np.cross(f_b, delta)) * dt
    if quantum > 0:
        quantise(dth, quantum, np.zeros(3))
    meta = dict(data.meta)
    meta["base_wobble"] = {"sigma": sigma, "tau": tau, "model": "Gauss-Markov rotation of the base, per axis"}
    return replace(data, dtheta=dth, dv=dv, meta=meta)


def realistic_options(wobble: bool = True, bias_model: str = "gm") -> FitOptions:
    r = REALISTIC
    return FitOptions(bias_model=bias_model, gyro_instability=r["gyro_bi_sigma"], gyro_correlation=r["gyro_bi_tau"],
                      accel_instability=r["accel_bi_sigma"], accel_correlation=r["accel_bi_tau"],
                      base_wobble=WOBBLE[0] if wobble else None, wobble_correlation=WOBBLE[1] if wobble else None)


def realistic_dataset(sc, proc, run: int, *, wobble: bool = True, field_n=None):
    """(dataset, true errors) of the realistic instrument: the simulator's sensor processes
    (:data:`REALISTIC`) on the scenario's turntable and timing, the base wobble and the gyro
    quantum applied after (:func:`add_base_wobble`)."""
    e = replace(sc.errors.draw(sc.seed, run), **REALISTIC)
    d = simulate_procedure(sc, proc, replace(e, gyro_quantum=0.0), run=run, field_n=field_n)
    w = WOBBLE if wobble else (0.0, 1.0)
    return add_base_wobble(d, w[0], w[1], REALISTIC["gyro_quantum"], 1000 + run), e


def realistic_consistency(procedure: str = "dwell-zyy-coil", runs: int = 10, *, rate_hz: float = 0.5,
                          bias_model: str = "gm", seed: int | None = None, ramps: bool = False,
                          timing: bool = False, wobble: bool = False) -> Consistency:
    """NEES per block over ``runs`` datasets of the realistic instrument (:data:`REALISTIC`,
    simulated by the project's simulator with its sensor processes; with ``ramps``, ``timing``
    and ``wobble`` the turntable, time stamps and base of :func:`realistic_scenario` and
    :data:`WOBBLE`), fitted with the Gauss-Markov states (``bias_model="gm"``) or the
    constant-bias model."""
    sc = realistic_scenario(rate_hz, ramps=ramps, timing=timing)
    if seed is not None:
        sc = sc.with_(seed=seed)
    proc = load_procedure(procedure)
    field_n = sc.field_n()
    opts = realistic_options(wobble, bias_model)

    def one_run(run):
        d, e = realistic_dataset(sc, proc, run, wobble=wobble, field_n=field_n)
        return fit(d, "default", prior=sc.errors, options=opts), e

    return _consistency_over(runs, one_run)


def efficiency(procedure: str = "dwell-zyy-coil", *, rate_hz: float = 0.5, run: int = 0,
               thermal_sigma_fixed: bool = True) -> list[tuple[str, float, float]]:
    """(name, fit sigma, CRB sigma) for the default model of ``procedure``; the thermal
    gradient at its 1-sigma magnitude along the cathode layout (so T_th is determined)."""
    sc = validation_scenario(rate_hz)
    proc = load_procedure(procedure)
    e = sc.errors.draw(sc.seed, run)
    if thermal_sigma_fixed:
        g = np.zeros((3, 3))
        g[0, 1] = g[1, 2] = g[2, 0] = sc.errors.thermal
        e = replace(e, thermal=g)
    res = fit(simulate_procedure(sc, proc, e, run=run), "default", prior=sc.errors)
    # the bound of the same problem: T_th unknown only where the fit estimated it
    crb = cramer_rao(sc, proc, e, proc.estimate, prior=sc.errors, estimate_tau=res.tau_estimated)
    out = list(zip(res.names, res.sigma.tolist(), crb.sigma.tolist()))
    if res.tau_estimated:
        out.append(("thermal_tau (log)", math.sqrt(res.cov[-1, -1]), math.sqrt(crb.cov[-1, -1])))
    return out


def accuracy(procedure: str, runs: int = 50, *, rate_hz: float = 0.5, vrw: float = 0.0,
             thermal: str = "drawn") -> dict:
    """Monte Carlo of the fit with the paper's magnitudes (``jo2023``, accelerometer noise
    ``vrw``): rms error and mean reported sigma of the per-attitude steady biases in the four
    stop attitudes of the 16-position scheme (deg/h; overall and the worst attitude and
    gyro), the magnetic sensitivity (deg/h/G) and T_th. ``thermal`` = ``"drawn"`` (normal draws of the
    table, as the paper) or ``"sigma"`` (every cathode entry at its 1-sigma magnitude)."""
    sc = validation_scenario(rate_hz, vrw=vrw)
    proc = load_procedure(procedure)
    eb, sb, em, sm, tz, held = [], [], [], [], [], 0
    field_n = sc.field_n()
    for run in range(runs):
        e = sc.errors.draw(sc.seed, run)
        if thermal == "sigma":
            g = np.zeros((3, 3))
            g[0, 1] = g[1, 2] = g[2, 0] = sc.errors.thermal
            e = replace(e, thermal=g)
        res = fit(simulate_procedure(sc, proc, e, run=run, field_n=field_n), "default", prior=sc.errors)
        th = to_vector(e)
        # the per-attitude biases that compensation needs: the stop attitudes of the
        # navigation scheme (jo2023-16)
        eb.append([np.array(row["bias"]) - np.asarray(row["L"]) @ th for row in res.scheme_attitude_bias])
        sb.append([np.sqrt(np.diag(row["cov"])) for row in res.scheme_attitude_bias])
        mag = [i for i, n in enumerate(res.names) if n.startswith("magnetic.")]
        if mag:
            a = np.linalg.pinv(res.E) @ th
            em.append(res.estimate[mag] - a[mag])
            sm.append(res.sigma[mag])
        if res.tau_estimated:
            tz.append(((res.tau - e.thermal_tau) / units.HOUR, res.tau_sigma / units.HOUR))
        else:
            held += 1
    eb, sb = np.array(eb), np.array(sb)                  # (runs, attitude, axis)
    out = {"procedure": procedure, "hours": proc.duration / units.HOUR, "runs": runs,
           "bias_rms_error": float(np.sqrt(np.mean(np.square(eb)))) / units.DEG_PER_H,
           "bias_max_rms_error": float(np.max(np.sqrt(np.mean(np.square(eb), axis=0)))) / units.DEG_PER_H,
           "bias_mean_sigma": float(np.mean(sb)) / units.DEG_PER_H,
           "bias_max_sigma": float(np.max(np.mean(sb, axis=0))) / units.DEG_PER_H}
    if em:
        out["magnetic_rms_error"] = float(np.sqrt(np.mean(np.square(em)))) / units.DEG_PER_H_PER_GAUSS
        out["magnetic_mean_sigma"] = float(np.mean(sm)) / units.DEG_PER_H_PER_GAUSS
    if tz:
        t = np.array(tz)
        out["tau_rms_error_h"] = float(np.sqrt(np.mean(t[:, 0] ** 2)))
        out["tau_mean_sigma_h"] = float(np.mean(t[:, 1]))
    out["tau_held"] = held
    return out


def _markdown(args) -> str:
    lines = []
    c = consistency(args.procedure, args.runs, rate_hz=args.rate)
    lines += [f"### Consistency: {c.runs} datasets of {args.procedure} at {args.rate:g} Hz "
              f"({c.seconds:.0f} s)", "", "| block | dimension | mean NEES | NEES / dimension |", "|---|---|---|---|"]
    for k, (v, dim) in c.nees.items():
        lines.append(f"| {k} | {dim} | {v:.2f} | {v / dim:.2f} |")
    worst = max(c.exceed.items(), key=lambda kv: kv[1])
    allz = np.mean(list(c.exceed.values()))
    lines += ["", f"3-sigma exceedances: {100 * allz:.2f} % of all parameter estimates; worst parameter "
              f"{worst[0]} {100 * worst[1]:.0f} %. T_th estimated in {len(c.tau_z)} runs "
              f"(rms of its normalised error {np.sqrt(np.mean(np.square(c.tau_z))):.2f}), held at its prior in "
              f"{c.tau_held} (thermal gradient too small to show a transient).", ""]
    eff = efficiency(args.procedure, rate_hz=args.rate)
    lines += [f"### Efficiency: reported sigma / Cramer-Rao bound from the raw samples ({args.procedure})", "",
              "| parameter | sigma / CRB |", "|---|---|"]
    for n, s, b in eff:
        lines.append(f"| {n} | {s / b:.3f} |")
    lines.append("")
    lines += ["### Accuracy with the paper's magnitudes (jo2023 Table 4, no accelerometer noise)", "",
              "| procedure | hours | thermal draw | per-attitude bias rms error / mean sigma (worst attitude and gyro) [deg/h] | "
              "magnetic rms error / mean sigma [deg/h/G] | T_th rms error / mean sigma [h] (held) |",
              "|---|---|---|---|---|---|"]
    for proc in ("dwell-zyy-coil", "dwell-zyy", "jo2023-16-long", "classic-18"):
        for th in ("drawn", "sigma"):
            a = accuracy(proc, args.acc_runs, rate_hz=args.rate, thermal=th)
            mag = (f"{a['magnetic_rms_error']:.5f} / {a['magnetic_mean_sigma']:.5f}" if "magnetic_rms_error" in a
                   else "not estimated")
            tau = (f"{a['tau_rms_error_h']:.2f} / {a['tau_mean_sigma_h']:.2f} ({a['tau_held']})" if "tau_rms_error_h" in a
                   else f"held ({a['tau_held']})")
            lines.append(f"| {proc} | {a['hours']:.2f} | {th} | {a['bias_rms_error']:.5f} / {a['bias_mean_sigma']:.5f} "
                         f"({a['bias_max_rms_error']:.5f} / {a['bias_max_sigma']:.5f}) | {mag} | {tau} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rins_cal.fit.validate", description=__doc__.split("\n")[0])
    p.add_argument("--procedure", default="dwell-zyy-coil")
    p.add_argument("--runs", type=int, default=100)
    p.add_argument("--acc-runs", type=int, default=50)
    p.add_argument("--rate", type=float, default=0.5)
    args = p.parse_args(argv)
    print(_markdown(args))
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
