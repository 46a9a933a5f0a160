"""``docs/realistic-instrument.md``: the budget of a navigation-grade RLG / quartz-flex RINS
(preset ``realistic-rlg``) with every realistic error source, and its before/after
calibration table with the turn-on repeatability.

    python -m rins_cal.reports.realistic --out docs [--force]

Everything in the document is computed by this command: the scenario's values and their
sources are read from the preset file, the budget is :func:`rins_cal.budget.run_budget`
(Monte Carlo and exact covariance), the calibration is a simulated ``dwell-zyy-coil``
dataset of the calibration turn-on (1 Hz, every error of the preset on) fitted with
:func:`rins_cal.fit.fit`'s defaults, and the
before/after rows are :func:`rins_cal.fit.after.before_after` (exact covariance).
"""
from __future__ import annotations

import argparse
import math
import re
import time
from pathlib import Path

import numpy as np

from .. import units
from ..config import InputError, find_file_or_preset
from ..scenario import load_scenario

__all__ = ["compute", "render", "main"]

DOC_NAME = "realistic-instrument.md"
SCENARIO = "realistic-rlg"
PROCEDURE = "dwell-zyy-coil"
NM = units.NM


def _preset_lines(path: Path) -> list[tuple[str, str, str]]:
    """(key, value, comment) of each ``[errors]`` line of the preset file."""
    out, section = [], ""
    for line in path.read_text(encoding="utf-8").splitlines():
        m = re.match(r"\s*\[(\w+)\]", line)
        if m:
            section = m.group(1)
            continue
        m = re.match(r"\s*(\w+)\s*=\s*(\"[^\"]*\"|\S+)\s*(#\s*(.*))?$", line)
        if m and section == "errors":
            out.append((m.group(1), m.group(2).strip('"'), (m.group(4) or "").strip()))
    return out


def quantisation_against_engine(sc, quantiser: str, *, runs: int = 12, hours: float = 2.0,
                                rate_hz: float | None = None) -> dict:
    """The simulator's gyro quantiser (``quantiser``: ``"dithered"`` or ``"counter"``, the
    scenario's quantum, every other error off) through the nonlinear strapdown, against the
    linear engine's quantisation row: ``runs`` runs of ``hours`` of the scenario's scheme.

    The quantiser's turn-on phase r_0 (``meta.truth.process_state0``) makes the first
    increment carry a constant r_0 - q/2 on top of the white part: with the strapdown started
    from the true attitude it is an initial attitude error phi(0) = -mat_ns(0) (r_0 - q/2)
    (variance q^2/12 an axis), which the row does not have (an alignment on the same counts
    would take it in). Each run's path of that phi(0) (linear engine) is taken off its
    nonlinear path; the mean square of what is left is set against the row, the raw mean square
    against the row plus the phase's exact mean square. Returns TRMS (m) and standard errors."""
    from ..linear import LinearEngine
    from ..navigate import navigate
    from ..rotation import quat_to_mat
    from ..sensors import N_PARAMS, PARAM_BLOCKS, SensorErrors
    from ..simulate import simulate
    from ..sources import Process

    if rate_hz is not None:
        sc = sc.with_(rate_hz=rate_hz)
    field = sc.field_n()
    q = sc.errors.gyro_quantum
    e = SensorErrors(gyro_quantum=q, gyro_quantiser=quantiser)
    eng = LinearEngine(sc, duration=hours * units.HOUR, output_step=60.0, field_n=field)
    row = eng.process_covariance((Process("gyro", "quantisation", q),))
    p_phase = np.zeros((N_PARAMS, N_PARAMS))
    blk = PARAM_BLOCKS["init_att"]
    p_phase[blk, blk] = np.eye(3) * q * q / 12.0
    ms_phase = eng.covariance(param_cov=p_phase, gyro_arw=0.0, accel_vrw=0.0, procs=()).mean_square
    ms, raw = [], []
    for run in range(runs):
        data = simulate(sc, e, run=run, duration=hours * units.HOUR, field_n=field)
        nl = navigate(data, output_step=60.0)
        r0 = np.asarray(data.meta["truth"]["process_state0"]["gyro"]["quantiser_remainder"], dtype=float)
        ph = eng.run(SensorErrors(init_att=-quat_to_mat(data.q_ns0) @ (r0 - q / 2.0)))
        ms.append(float(np.mean((nl.north - ph.north) ** 2 + (nl.east - ph.east) ** 2)))
        raw.append(float(np.mean(nl.north ** 2 + nl.east ** 2)))

    def stats(x):
        x = np.asarray(x)
        mean, se = float(x.mean()), float(x.std(ddof=1) / math.sqrt(len(x)))
        return mean, se, math.sqrt(mean), se / (2.0 * math.sqrt(mean))

    m, m_se, t, t_se = stats(ms)
    mr, mr_se, tr, tr_se = stats(raw)
    return {"quantiser": quantiser, "runs": runs, "hours": hours, "rate_hz": sc.rate_hz,
            "quantum_arcsec": q / units.ARCSEC, "ms": m, "ms_se": m_se, "trms": t, "se": t_se,
            "ms_raw": mr, "ms_raw_se": mr_se, "trms_raw": tr, "se_raw": tr_se,
            "ms_linear": row.mean_square, "linear": row.trms, "ms_phase": ms_phase,
            "linear_with_phase": math.sqrt(row.mean_square + ms_phase),
            "z": (m - row.mean_square) / m_se, "z_raw": (mr - row.mean_square - ms_phase) / mr_se}


def compute(*, runs: int = 50, runner=None, progress=None) -> dict:
    from ..budget import run_budget
    from ..fit import calibration_from_fit, fit
    from ..fit.after import before_after
    from ..fit.calibration import calibration_from_doc
    from ..procedure import load_procedure, simulate_procedure
    from ..sensors import prior_covariance

    t0 = time.perf_counter()
    sc = load_scenario(SCENARIO)
    tb = time.perf_counter()
    budget = run_budget(sc, runs=runs, runner=runner, progress=progress)
    t_budget = time.perf_counter() - tb
    sc_cal, proc = sc.with_(rate_hz=1.0), load_procedure(PROCEDURE)
    # the calibration turn-on's data with every error of the preset on (constant errors, bias
    # instability, rate random walk, quantisation, white noise), fitted with the defaults
    # (the bias model chosen by the likelihood, the consistency report)
    data = simulate_procedure(sc_cal, proc, run=0)
    res = fit(data)
    cons = res.consistency
    full_fit = {"selection": [x for x in res.selection if x.startswith("bias model")],
                "groups": {k: (g["chi2"], g["expected"], g["ok"]) for k, g in cons["groups"].items()},
                "warnings": list(cons["warnings"]), "rejected": len(cons["rejected"])}
    cal = calibration_from_doc(calibration_from_fit(res, dataset_meta=data.meta))
    resid = cal.residual_covariance(prior_covariance(sc.errors))
    after = run_budget(sc, runs=runs, runner=runner, after_cov=resid,
                       after_label=f"after calibration ({PROCEDURE}, 1 Hz, fitted; mission turn-on)")
    rows = before_after(cal, SCENARIO)
    jo = run_budget(load_scenario("jo2023"), sources=["all"], runs=runs, runner=runner)
    # rows whose Monte Carlo is more than 3 standard errors off: the same row with 20x the runs
    from ..budget import engine_for
    eng = engine_for(sc)
    recheck = {}
    for r in budget.rows:
        if math.isfinite(r.z) and abs(r.z) > 3 and r.name != "all":
            mc = eng.monte_carlo(sc.errors.only(r.name), 20 * runs, sc.seed)
            recheck[r.name] = (20 * runs, mc.trms_total, mc.trms_stderr, r.trms_cov)
    quant = {k: quantisation_against_engine(sc, k, runs=24) for k in ("dithered", "counter")}
    return {"scenario": sc, "budget": budget, "quant": quant, "full_fit": full_fit, "after": after, "rows": rows, "jo2023_all": jo.row("all"),
            "preset": _preset_lines(find_file_or_preset(SCENARIO, "rins_cal.presets.scenarios", "scenario")),
            "t_budget": t_budget, "recheck": recheck, "elapsed": time.perf_counter() - t0, "runs": runs}


def _f(x, digits=3) -> str:
    if x is None or not math.isfinite(x):
        return "–"
    if x == 0:
        return "0"
    return f"{x:.{digits}g}" if 1e-3 <= abs(x) < 1e5 else f"{x:.{max(digits - 1, 1)}e}"


def render(rep: dict) -> str:
    from ..fit.after import AFTER_NOTE, markdown

    b, sc = rep["budget"], rep["scenario"]
    out = []
    a = out.append
    a("<!-- Generated by `python -m rins_cal.reports.realistic --out docs` (rins_cal/reports/realistic.py). "
      "Do not edit by hand: regenerate. -->")
    a("")
    a("# A realistic instrument: navigation-grade RLG / quartz-flex RINS")
    a("")
    a("The paper's table (`jo2023`) is an idealised instrument. The preset `realistic-rlg` keeps its site, "
      "100 h, 16-position scheme and its thermal and geomagnetic models, and adds every error of SPEC's "
      "\"Realistic instrument\" at a typical value: bias instability (first-order Gauss-Markov), rate random "
      "walk, quantisation of the increments, accelerometer white noise, and the turn-on repeatability of bias "
      "and scale factor between the calibration turn-on and the mission turn-on. Regenerate with")
    a("")
    a("    python -m rins_cal.reports.realistic --out docs --force")
    a("")
    a("## 1. The preset and where each value comes from")
    a("")
    a("`rins_cal/presets/scenarios/realistic-rlg.toml` (the file's header lists the references):")
    a("")
    a("| key | value | source |")
    a("|---|---|---|")
    for k, v, c in rep["preset"]:
        # brackets escaped: "[assumed] [DS]" would read as a Markdown reference link
        a(f"| `{k}` | {v} | {c.replace('[', chr(92) + '[').replace(']', chr(92) + ']')} |")
    a("")
    # ---------------------------------------------------------------- budget
    s = b.summary
    a("## 2. The 100 h budget")
    a("")
    a(f"`rins-cal budget --scenario realistic-rlg`: {s['runs']} Monte Carlo runs (seed {s['seed']}) and the exact "
      "covariance of the linear engine, each source alone and all together; TRMS of the horizontal position "
      "error in NM. z = (MC − cov) / standard error of the MC.")
    a("")
    a("| source | magnitude | MC | ± | cov | z | var % |")
    a("|---|---|---|---|---|---|---|")
    for r in b.rows:
        a(f"| {r.label} | {r.magnitude} | {_f(r.trms_mc / NM)} | {_f(r.trms_mc_stderr / NM, 2)} | "
          f"{_f(r.trms_cov / NM)} | {_f(r.z, 2)} | {_f(r.variance_pct, 2) if r.variance_pct is not None else '–'} |")
    a("")
    zs = [abs(r.z) for r in b.rows if math.isfinite(r.z)]
    jo = rep["jo2023_all"]
    allr = b.row("all")
    byname = {r.name: r for r in b.rows}

    def cov(name):
        return byname[name].trms_cov / NM
    for name, (n, tr, se, cv) in rep["recheck"].items():
        a(f"The {byname[name].label.lower()} row is {abs(byname[name].z):.1f} standard errors off with "
          f"{rep['runs']} runs: it has few random numbers per run (a skewed mean square, whose standard error the "
          f"runs themselves underestimate when they fall low); with {n} runs it gives {_f(tr / NM)} ± "
          f"{_f(se / NM, 2)} NM against {_f(cv / NM)} NM (z = {(tr - cv) / se:+.1f}).")
        a("")
    a(f"Monte Carlo and covariance agree within {max(zs):.1f} standard errors on every row. All sources "
      f"together: {_f(allr.trms_cov / NM)} NM, against {_f(jo.trms_cov / NM)} NM for the paper's idealised table "
      f"(`jo2023`). The budget took {rep['t_budget']:.1f} s wall on this machine (shared with other jobs; "
      "`benchmarks/` measures the speed).")
    a("")
    a("What the new rows show:")
    a("")
    a(f"* **Bias instability** (Gauss-Markov, carried as extra states, exact per piece): gyro "
      f"{_f(cov('gyro_bias_instability'))} NM, accelerometer {_f(cov('accel_bias_instability'))} NM. The rotation "
      "modulates the slowly varying bias as it does a constant one; what is left is the part that changes "
      "within a cycle. Checked against the Lyapunov equation with the bias in the IMU frame "
      "(`tests/test_sources.py`), and in its limits against a random constant (tau >> T) and white noise "
      "(tau << T).")
    a(f"* **Rate random walk**: gyro {_f(cov('gyro_rate_random_walk'))} NM, accelerometer "
      f"{_f(cov('accel_rate_random_walk'))} NM.")
    a(f"* **Quantisation**: gyro {_f(cov('gyro_quantisation'))} NM, accelerometer {_f(cov('accel_quantisation'))} NM. "
      "With the remainder carried, the summed increments are exact to one quantum, so at rest the attitude "
      "(velocity) error it causes stays within one quantum: no random walk. Turning, the bounded error in the "
      "IMU frame is turned with the IMU and leaves a random walk of density (r q)^2 dt / 12 across the turn "
      "axis (summation by parts; checked against pulse counting integrated into an attitude). That, not the "
      "tilt jitter, makes the gyro row. The model assumes the remainder is uniform and independent from "
      "sample to sample, as the dither of a mechanically dithered RLG makes it: the preset's gyro quantiser "
      "is `dithered` (`gyro_quantiser`, `rins_cal.processes`: the counter sees the true increment plus the "
      "dither angle, which is subtracted after counting). Its accelerometer quantiser is a `counter` "
      "(a V/F converter has no dither), for which the accelerometer row is not a bound (below).")
    qd, qc = rep["quant"]["dithered"], rep["quant"]["counter"]
    a(f"* **The quantisers through the nonlinear strapdown.** The simulator's gyro quantiser alone, "
      f"{qd['quantum_arcsec']:g} arcsec, {qd['runs']} runs of {qd['hours']:g} h at {qd['rate_hz']:g} Hz each, "
      "against the linear engine's row "
      f"({_f(qd['linear'])} m). The quantiser's random turn-on phase r_0 puts a constant r_0 − q/2 into the "
      "first increment: with the strapdown started from the true attitude, an initial attitude error of "
      f"q/√12 an axis ({_f(math.sqrt(qd['ms_phase']))} m alone, exact covariance), which an alignment on the "
      "same counts would take in; the row does not have it. Each run's path of that error (linear engine, "
      "from the recorded phase) is taken off, and the rest is set against the row "
      "(`rins_cal.reports.realistic.quantisation_against_engine`):")
    a("")
    a("| quantiser | TRMS, phase taken off (m) | ± | linear row (m) | z | TRMS as simulated (m) | ± | row + phase (m) |")
    a("|---|---|---|---|---|---|---|---|")
    for qz in (qd, qc):
        a(f"| {qz['quantiser']} | {_f(qz['trms'])} | {_f(qz['se'], 2)} | {_f(qz['linear'])} | {_f(qz['z'], 2)} | "
          f"{_f(qz['trms_raw'])} | {_f(qz['se_raw'], 2)} | {_f(qz['linear_with_phase'])} |")
    a("")
    a("  z = (MC mean square − row) / its standard error. The dithered quantiser is what the row models "
      "(tests: `tests/test_processes.py`, a default test at 10 Hz and a slow one at 100 Hz). The undithered "
      "counter is not covered: at rest an axis with (almost) no rate (the one pointing east in each stop of "
      "this scheme) keeps its remainder through the stop and gets a fresh one in each turn, a tilt of up to "
      "one quantum held for a stop, which the white model does not have; the linear engine does not model "
      "that case.")
    a(f"* **Accelerometer white noise** (VRW): {_f(cov('accel_random_walk'))} NM (against the Schuler closed form "
      "in the tests).")
    a(f"* **Turn-on repeatability**: gyro {_f(cov('gyro_turn_on'))} NM, accelerometer {_f(cov('accel_turn_on'))} NM "
      "before calibration (a further constant bias and scale factor, which the rotation treats like the "
      "calibrated ones); after calibration it is what is left of bias and scale factor (section 3).")
    a("")
    # ---------------------------------------------------------------- before / after
    a("## 3. Before and after calibration, with the turn-on repeatability")
    a("")
    a(f"A calibration dataset of the calibration turn-on (procedure `{PROCEDURE}`, 1 Hz, draw 0 of the table, "
      "constant errors and white noise) "
      "simulated (`rins_cal.procedure.simulate_procedure`) and fitted (`rins_cal.fit.fit`, as `rins-cal fit`); "
      "its residual covariance is the \"after\" of each calibrated source. The mission is "
      "another turn-on: its bias and scale factor differ by the repeatability, which no calibration removes, so "
      "the \"after\" of everything adds the repeatability covariance. " + AFTER_NOTE)
    a("")
    a("Exact covariance (`python -m rins_cal.fit.after CALIBRATION --scenario realistic-rlg`):")
    a("")
    a(markdown(rep["rows"]))
    a("")
    a("The budget's after section (`rins-cal budget --scenario realistic-rlg --calibration CALIBRATION`), "
      "Monte Carlo and covariance:")
    a("")
    a("| source | MC | ± | cov | z |")
    a("|---|---|---|---|---|")
    for r in rep["after"].rows:
        if r.section == "after":
            a(f"| {r.label} | {_f(r.trms_mc / NM)} | {_f(r.trms_mc_stderr / NM, 2)} | {_f(r.trms_cov / NM)} | "
              f"{_f(r.z, 2)} |")
    a("")
    rows = {r["source"]: r for r in rep["rows"]}
    rep_after = math.hypot(rows["gyro_turn_on"]["after"], rows["accel_turn_on"]["after"])
    a(f"After calibration the repeatability ({_f(rep_after)} NM together) is larger than what the calibration "
      f"leaves of the gyro bias ({_f(rows['gyro_bias']['after'])} NM) and scale factor "
      f"({_f(rows['gyro_scale_factor']['after'])} NM): a budget without it would promise the mission a "
      "calibration it cannot keep. The noise processes (random walks, bias instability, quantisation) and the "
      "initial attitude are not calibration terms and stay.")
    a("")
    ff = rep["full_fit"]
    groups = ", ".join(f"{k} {c:.0f} / {x:.0f} ({'ok' if ok else 'out of range' if ok is False else 'not judged'})"
                       for k, (c, x, ok) in ff["groups"].items())
    sel = "; ".join(ff["selection"]) or "no bias-model selection reported"
    warn = ("no warning" if not ff["warnings"] else
            f"{len(ff['warnings'])} warning(s): " + "; ".join(w.split(':')[0] for w in ff["warnings"]))
    a(f"The calibration data carry every error of the preset at the calibration turn-on (constant errors, "
      f"bias instability, rate random walk, quantisation, white noise; {PROCEDURE} at 1 Hz), fitted with "
      f"`rins-cal fit`'s defaults: {sel}. Its consistency report (chi2 against its expectation): {groups}; "
      f"{ff['rejected']} block(s) down-weighted; {warn}.")
    a("")
    a(f"Generated in {rep['elapsed']:.0f} s.")
    return "\n".join(out) + "\n"


def build(out_dir="docs", *, runs: int = 50, runner=None, force: bool = False, progress=None) -> Path:
    from ..outputs import atomic_write_text

    from . import document_path

    out_dir = Path(out_dir)
    doc = document_path(out_dir, DOC_NAME, force)
    rep = compute(runs=runs, runner=runner, progress=progress)
    atomic_write_text(doc, render(rep))
    return doc


def main(argv=None) -> int:
    from ..parallel import TaskRunner

    p = argparse.ArgumentParser(prog="python -m rins_cal.reports.realistic", description=__doc__.split("\n")[0])
    p.add_argument("--out", default="docs")
    p.add_argument("--runs", type=int, default=50)
    p.add_argument("--scheduler", default="sync")
    p.add_argument("--force", action="store_true")
    args = p.parse_args(argv)
    try:
        with TaskRunner(args.scheduler) as runner:
            doc = build(args.out, runs=args.runs, runner=runner, force=args.force)
    except InputError as exc:
        print(f"error: {exc}")
        return 2
    print(f"wrote {doc}")
    return 0


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
