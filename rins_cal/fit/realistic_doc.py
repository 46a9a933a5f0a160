"""``python -m rins_cal.fit.realistic_doc`` regenerates ``docs/realistic-calibration.md``:
the calibration on the issue's realistic instrument, measured.

* consistency over ``--runs`` datasets of ``dwell-zyy-coil`` (the simulator's sensor
  processes: 0.002 deg/h Gauss-Markov with 1 h correlation, 1 arcsec gyro quantum,
  20 ug/sqrt(Hz), 3 ug / 1 h accelerometer instability; a 1 arcsec / 10 min Gauss-Markov
  base wobble; time stamps with jitter and dropped samples), fitted with the Gauss-Markov
  and wobble states: NEES / dimension per parameter group, and on the same runs the
  accuracy of the per-attitude biases (the 16-position scheme's stop attitudes) and of the
  magnetic sensitivity;
* the bias model that ``--bias-model auto`` chooses on the first datasets;
* the reported sigmas against the Cramer-Rao bound with the processes
  (:mod:`rins_cal.fit.crb_process`) on a short procedure with trapezoidal turns (1 s ramps)
  at 10 Hz, and against the white-noise bound (:mod:`rins_cal.fit.crb`'s noise model).
"""
from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

from .. import units
from ..outputs import atomic_write_text
from ..procedure import Procedure, load_procedure
from ..sensors import to_vector
from .crb_process import Processes, process_cramer_rao
from .estimate import fit
from .validate import (REALISTIC, WOBBLE, _blocks, realistic_dataset, realistic_options,
                       realistic_scenario)

__all__ = ["short_procedure", "realistic_runs", "efficiency_table", "main"]


def short_procedure(model: str = "gyro_bias, gyro_scale, gyro_misalign, accel_bias, accel_scale:yz",
                    stop: float = 1200.0) -> Procedure:
    """Seven 20-minute stops (gravity along -z, +z, +z, y, y, -y, -y) and six 180/90 deg
    turns about E and U: a 2.4 h calibration for bounds and fast checks."""
    r6 = math.radians(6.0)
    steps = [{"stop": stop}]
    for ax, ang in (("E", math.pi), ("U", math.pi), ("E", math.pi / 2), ("U", math.pi), ("E", math.pi),
                    ("U", -math.pi)):
        steps += [{"turn": ax, "angle": ang, "rate": r6}, {"stop": stop}]
    return Procedure.from_dict({"name": "short-7", "steps": steps, "estimate": model,
                                "description": "7 stops of 20 min, 6 turns; rins_cal.fit.realistic_doc"})


def realistic_runs(runs: int, rate_hz: float = 1.0, seed: int = 31, progress=None, ramps: bool = False) -> dict:
    """NEES per block, per-attitude bias and magnetic errors over ``runs`` realistic datasets
    (``ramps``: trapezoidal turns with 1 s ramps, which need about 10 Hz data)."""
    sc = realistic_scenario(rate_hz, ramps=ramps, timing=True).with_(seed=seed)
    proc = load_procedure("dwell-zyy-coil")
    field_n = sc.field_n()
    opts = realistic_options(True)
    acc, eb, sb, em, sm = {}, [], [], [], []
    t0 = time.perf_counter()
    for run in range(runs):
        d, e = realistic_dataset(sc, proc, run, wobble=True, field_n=field_n)
        res = fit(d, "default", prior=sc.errors, options=opts)
        th = to_vector(e)
        blocks, _ = _blocks(res, th)
        for k, v in blocks.items():
            acc.setdefault(k, []).append(v)
        eb.append([np.array(row["bias"]) - np.asarray(row["L"]) @ th for row in res.scheme_attitude_bias])
        sb.append([np.sqrt(np.diag(row["cov"])) for row in res.scheme_attitude_bias])
        mag = [i for i, n in enumerate(res.names) if n.startswith("magnetic.")]
        a = np.linalg.pinv(res.E) @ th
        em.append(res.estimate[mag] - a[mag])
        sm.append(res.sigma[mag])
        if progress:
            progress(run + 1, runs, time.perf_counter() - t0)
    eb, sb = np.array(eb), np.array(sb)
    return {"runs": runs, "rate_hz": rate_hz, "ramps": ramps, "seconds": time.perf_counter() - t0,
            "nees": {k: (float(np.mean([x for x, _ in v])), v[0][1]) for k, v in acc.items()},
            "bias_rms_error": float(np.sqrt(np.mean(eb ** 2))) / units.DEG_PER_H,
            "bias_max_rms_error": float(np.max(np.sqrt(np.mean(eb ** 2, axis=0)))) / units.DEG_PER_H,
            "bias_mean_sigma": float(np.mean(sb)) / units.DEG_PER_H,
            "magnetic_rms_error": float(np.sqrt(np.mean(np.square(em)))) / units.DEG_PER_H_PER_GAUSS,
            "magnetic_mean_sigma": float(np.mean(sm)) / units.DEG_PER_H_PER_GAUSS}


def auto_choice(runs: int, rate_hz: float = 1.0, seed: int = 31) -> list:
    """What ``--bias-model auto`` picks on the first realistic datasets and on the same
    datasets without the instabilities (constant biases)."""
    from dataclasses import replace
    sc = realistic_scenario(rate_hz, ramps=False, timing=True).with_(seed=seed)
    proc = load_procedure("dwell-zyy-coil")
    out = []
    for run in range(runs):
        for label, extra in (("Gauss-Markov instability", {}),
                             ("constant biases", {"gyro_bi_sigma": 0.0, "accel_bi_sigma": 0.0})):
            d, e = realistic_dataset(sc, proc, run, wobble=False)
            if extra:
                from ..procedure import simulate_procedure
                e = replace(e, **extra)
                d = simulate_procedure(sc, proc, e, run=run)
            res = fit(d, "default", prior=sc.errors)
            out.append((run, label, res.bias_model.get("table", [])))
    return out


def efficiency_table(rate_hz: float = 10.0, run: int = 2) -> list:
    """(name, fit sigma, process CRB sigma, white-noise CRB sigma) on :func:`short_procedure`
    with trapezoidal turns, time stamps, the processes and the wobble."""
    proc = short_procedure()
    sc = realistic_scenario(rate_hz, ramps=True, timing=True)
    opts = realistic_options(True)
    d, e = realistic_dataset(sc, proc, run, wobble=True)
    res = fit(d, proc.estimate, prior=sc.errors, options=opts)
    crb = process_cramer_rao(sc, proc, e, proc.estimate, prior=sc.errors, options=opts,
                             processes=Processes.of(e, WOBBLE))
    white = process_cramer_rao(sc, proc, e, proc.estimate, prior=sc.errors, options=opts,
                               processes=Processes(e.gyro_arw, e.accel_vrw))
    return list(zip(res.names, res.sigma.tolist(), crb.sigma.tolist(), white.sigma.tolist())), res


def _markdown(args) -> str:
    def progress(k, n, s):
        print(f"  realistic run {k}/{n} ({s:.0f} s)", flush=True)

    r = REALISTIC
    lines = ["# Calibration on the realistic instrument, measured", "",
             "Generated by `python -m rins_cal.fit.realistic_doc "
             f"--runs {args.runs} --rate {args.rate:g}{' --ramps' if args.ramps else ''}` (module docstring: what is run).", "",
             "The instrument (issue 9): gyro bias instability "
             f"{r['gyro_bi_sigma'] / units.DEG_PER_H:g} deg/h Gauss-Markov with {r['gyro_bi_tau'] / units.HOUR:g} h "
             f"correlation, {r['gyro_quantum'] / units.ARCSEC:g} arcsec gyro quantum, "
             f"{r['accel_vrw'] / units.UG:g} ug/sqrt(Hz) accelerometer noise, accelerometer instability "
             f"{r['accel_bi_sigma'] / units.UG:g} ug / {r['accel_bi_tau'] / units.HOUR:g} h, base wobble "
             f"{WOBBLE[0] / units.ARCSEC:g} arcsec Gauss-Markov ({WOBBLE[1] / 60:g} min), time stamps with 0.3-sample "
             "jitter and 1e-5 dropped samples; trapezoidal turns (1 s ramps) "
             + ("in the consistency runs and " if args.ramps else "") + "in the bound section (they need "
             "10 Hz data: the fit follows the measured path of a turn sample by sample).", ""]
    c = realistic_runs(args.runs, args.rate, progress=progress, ramps=args.ramps)
    turns = "trapezoidal turns, 1 s ramps" if c["ramps"] else "constant-rate turns"
    lines += [f"## Consistency over {c['runs']} datasets (dwell-zyy-coil, {c['rate_hz']:g} Hz, {turns}, "
              f"{c['seconds']:.0f} s)",
              "", "Fitted with `--bias-model gm` and the wobble states (the processes' parameters given). With "
              f"{c['runs']} runs the mean of chi2_d / d scatters by sqrt(2 / (d runs)): "
              f"{math.sqrt(2 / (3 * c['runs'])):.2f} for d = 3.", "",
              "| block | dimension | NEES / dimension | in [0.7, 1.4] |", "|---|---|---|---|"]
    for k, (v, dim) in c["nees"].items():
        lines.append(f"| {k} | {dim} | {v / dim:.2f} | {'yes' if 0.7 <= v / dim <= 1.4 else 'NO'} |")
    lines += ["", "## Accuracy on realistic data (the same runs)", "",
              "| quantity | rms error | mean reported sigma | limit of the idealised validation |", "|---|---|---|---|",
              f"| per-attitude steady gyro bias, 16-position attitudes (all) [deg/h] | {c['bias_rms_error']:.5f} | "
              f"{c['bias_mean_sigma']:.5f} | 0.001 (10 % of the thermal-gradient magnitude) |",
              f"| per-attitude bias, worst attitude and gyro [deg/h] | {c['bias_max_rms_error']:.5f} | | 0.001 |",
              f"| magnetic sensitivity (9 entries) [deg/h/G] | {c['magnetic_rms_error']:.5f} | "
              f"{c['magnetic_mean_sigma']:.5f} | 0.0005 (10 % of the magnetic magnitude) |", "",
              "So on realistic data the magnetic sensitivity "
              + ("still meets" if c["magnetic_rms_error"] < 0.0005 else "no longer meets")
              + " the idealised validation's 10 % limit, and the per-attitude biases "
              + ("still meet it" if c["bias_max_rms_error"] < 0.001 else
                 f"do not: the bias instability itself (the states spread the {r['gyro_bi_sigma'] / units.DEG_PER_H:g}"
                 " deg/h process over the record) sets their error, and the reported sigma follows it (ratio "
                 f"{c['bias_rms_error'] / c['bias_mean_sigma']:.2f})") + ".", ""]
    if args.auto:
        lines += ["## The bias model `--bias-model auto` chooses", "",
                  "| run | data | choice |", "|---|---|---|"]
        for run, label, table in auto_choice(args.auto, args.rate):
            lines.append(f"| {run} | {label} | {'; '.join(table)} |")
        lines.append("")
    if args.crb:
        rows, res = efficiency_table()
        lines += ["## Reported sigmas against the Cramer-Rao bound with the processes", "",
                  "Short procedure (`realistic_doc.short_procedure`, 2.4 h), 10 Hz, trapezoidal turns with 1 s "
                  "ramps, time stamps, the processes and the wobble; one dataset. The bound: exact Gaussian "
                  "likelihood of the block sums with the processes' covariance, the mean from the simulator "
                  "(`fit/crb_process.py`). The white-noise bound is what ignoring the processes would claim.", "",
                  "| parameter | sigma / process CRB | sigma / white-noise CRB |", "|---|---|---|"]
        for n, s, b, w in rows:
            lines.append(f"| {n} | {s / b:.3f} | {s / w:.2f} |")
        g = res.consistency.get("groups", {})
        lines += ["", "Turn residuals of that fit (chi2 against its expectation): " + ", ".join(
            f"{k} {v['chi2']:.0f} / {v['expected']:.0f}" for k, v in g.items() if k.endswith("turns")) + ".", ""]
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m rins_cal.fit.realistic_doc", description=__doc__.split("\n")[0])
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--rate", type=float, default=1.0)
    p.add_argument("--ramps", action="store_true",
                   help="trapezoidal turns (1 s ramps) in the consistency runs (use --rate 10)")
    p.add_argument("--auto", type=int, default=2, help="datasets on which to show the auto bias model (0: none)")
    p.add_argument("--no-crb", dest="crb", action="store_false")
    p.add_argument("-o", "--output", default=os.path.join("docs", "realistic-calibration.md"))
    args = p.parse_args(argv)
    text = _markdown(args)
    atomic_write_text(args.output, text + "\n")
    print(f"wrote {args.output}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
