"""``rins-cal fit``: calibrate from a calibration dataset and write a calibration file."""
from __future__ import annotations

import argparse
import importlib
import time

from .. import units
from ..config import InputError
from .common import check_output


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("fit", help="calibrate: fit a calibration dataset on a GTSAM factor graph",
                       description="Estimate the per-attitude gyro biases, the thermal-gradient model, the "
                                   "magnetic sensitivity and the classic bias / scale factor / misalignment "
                                   "terms from a calibration dataset (rins-cal simulate --procedure ...), "
                                   "with covariances, and write a calibration file (JSON).")
    p.add_argument("dataset", help="calibration dataset (.npz)")
    p.add_argument("-o", "--output", required=True, help="calibration file to write (.json)")
    p.add_argument("--model", default="default",
                   help="terms to estimate: 'default' (the procedure's), 'auto' (all the procedure observes), "
                        "or a list like 'gyro_bias, thermal:z, magnetic:per-axis' (see docs/calibration.md)")
    p.add_argument("--prior", help="scenario preset or TOML whose [errors] table is the data-sheet prior "
                                   "(default: the table recorded with the dataset, else jo2023)")
    p.add_argument("--base-tilt", type=float, default=1.0, help="1-sigma levelling of the stand, mrad (default 1)")
    p.add_argument("--base-heading", type=float, default=1.0, help="1-sigma heading of the stand, deg (default 1)")
    p.add_argument("--block", type=float, default=300.0, help="block length within a stop, s (default 300)")
    p.add_argument("--max-sigma-ratio", type=float, default=1.0 / 3.0,
                   help="refuse a term determined worse than this fraction of its magnitude (default 1/3)")
    p.add_argument("--bias-model", default="auto", choices=("auto", "constant", "gm"),
                   help="time-varying biases as states of the graph: 'gm' Gauss-Markov states per block, "
                        "'constant' none, 'auto' (default): chosen by the likelihood of the block sums, with the "
                        "instability's sigma and correlation time from the data (or the options where given)")
    p.add_argument("--gyro-instability", help="gyro bias instability, Gauss-Markov sigma, e.g. '0.002 deg/h'")
    p.add_argument("--gyro-correlation", help="its correlation time, e.g. '1 h'")
    p.add_argument("--accel-instability", help="accelerometer bias instability, e.g. '3 ug'")
    p.add_argument("--accel-correlation", help="its correlation time, e.g. '1 h'")
    p.add_argument("--base-wobble", help="base wobble (rotation about E, N, U), Gauss-Markov sigma, e.g. '1 arcsec'")
    p.add_argument("--wobble-correlation", help="its correlation time, e.g. '10 min'")
    p.add_argument("--robust", type=float, default=5.0,
                   help="Huber threshold on a block's whitened residual norm (default 5; 0 = plain least squares)")
    p.add_argument("--strict", action="store_true",
                   help="exit with status 3 when the consistency report has warnings (the calibration is still written)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    return p


_QUANTITIES = (("gyro_instability", "rate"), ("gyro_correlation", "time"), ("accel_instability", "acceleration"),
               ("accel_correlation", "time"), ("base_wobble", "angle"), ("wobble_correlation", "time"))


def _quantities(args) -> dict:
    from ..units import parse_quantity
    out = {}
    for name, dim in _QUANTITIES:
        v = getattr(args, name)
        if v is None:
            continue
        try:
            q = parse_quantity(v, dim)
        except (ValueError, InputError) as exc:
            raise InputError(f"--{name.replace('_', '-')} {v!r}: {exc}", key="--" + name.replace("_", "-"),
                             fix="give a number with a unit, e.g. '0.002 deg/h', '1 h', '3 ug', '1 arcsec'") from None
        if not q > 0:
            raise InputError(f"--{name.replace('_', '-')} must be positive", key="--" + name.replace("_", "-"))
        out[name] = q
    return out


def run(args) -> int:
    from ..dataset import content_id, read_dataset

    out = check_output(args.output, args.force)
    for name, v in (("--base-tilt", args.base_tilt), ("--base-heading", args.base_heading), ("--block", args.block),
                    ("--max-sigma-ratio", args.max_sigma_ratio)):
        if not v > 0:
            raise InputError(f"{name} must be positive, got {v}", key=name)
    from pathlib import Path
    if Path(args.dataset).is_dir():
        raise InputError("is a directory, not a dataset file", source=args.dataset,
                         fix="give the dataset file inside it (e.g. cal.npz)")
    quantities = _quantities(args)
    t0 = time.perf_counter()
    # not the truth q_ns, label, turn; memory-mapped, CRC and NaN checked in one pass (no copy of the data)
    # (GTSAM imported meanwhile, while a forked process runs the CRC and NaN pass)
    data = read_dataset(args.dataset, members=("t_stamp", "encoder", "temperature"), mmap=True, verify=True,
                        alongside=lambda: importlib.import_module("rins_cal.fit"))
    t_read = time.perf_counter() - t0
    from ..fit import FitOptions, calibration_from_fit, fit, write_calibration
    from ..fit.calibration import calibration_from_doc
    from ..fit.estimate import default_prior_table
    from ..sensors import SensorErrors
    if args.prior:
        from ..scenario import load_scenario
        prior, prior_source = load_scenario(args.prior).errors, f"scenario {args.prior}"
    else:
        prior, prior_source = default_prior_table(data.meta)
    opts = FitOptions(block_time=args.block, max_sigma_ratio=args.max_sigma_ratio,
                      base_tilt=args.base_tilt * units.MRAD, base_heading=args.base_heading * units.DEG,
                      bias_model=args.bias_model, robust=args.robust, strict=args.strict, **quantities)
    res = fit(data, args.model, prior=prior, options=opts, source=args.dataset)
    t_fit = time.perf_counter() - t0 - t_read
    doc = calibration_from_fit(res, dataset_path=args.dataset, dataset_meta=data.meta, prior_source=prior_source,
                               sha256=None)
    doc["dataset"]["content_id"] = content_id(args.dataset)   # zip CRCs (verified by the read) + meta; no data pass
    cal = calibration_from_doc(doc)
    truth = SensorErrors.from_dict(data.meta["truth"]["errors"]) if "errors" in data.meta.get("truth", {}) else None
    path = write_calibration(out, doc, overwrite=args.force)  # the file first: a closed stdout must not lose it
    print(_report(res, cal, doc, truth, data))
    print(f"wrote {path} (read {t_read:.2f} s, fit {t_fit:.2f} s, {data.n} samples)")
    if args.strict and res.warnings:
        from ..fit.consistency import STRICT_EXIT
        import sys
        print(f"--strict: {len(res.warnings)} consistency warning(s); exit status {STRICT_EXIT}", file=sys.stderr)
        return STRICT_EXIT
    return 0


def _report(res, cal, doc, truth, data) -> str:
    proc = data.meta.get("procedure") or {}
    lines = [f"calibration of {proc.get('name', '?')} ({data.n * data.dt / units.HOUR:.2f} h at "
             f"{data.rate_hz:g} Hz), model: {res.spec.text}"]
    for s in res.selection:
        lines.append(f"  {s}")
    head = f"{'parameter':<22} {'unit':>8} {'estimate':>12} {'1-sigma':>10}"
    if truth is not None:
        head += f" {'truth':>12} {'error':>11} {'err/sig':>8}"
    lines += ["", head, "-" * len(head)]
    for row in cal.table_rows(truth):
        s = f"{row['name']:<22} {row['unit']:>8} {row['estimate']:>12.5g} {row['sigma']:>10.3g}"
        if truth is not None:
            s += f" {row['truth']:>12.5g} {row['error']:>11.3g} {row['error'] / row['sigma']:>8.2f}"
        lines.append(s)
    tt = doc["thermal_tau"]
    if tt["estimated"]:
        s = f"{'thermal_tau':<22} {'h':>8} {tt['value'] / units.HOUR:>12.5g} {tt['sigma'] / units.HOUR:>10.3g}"
        if truth is not None:
            tr = truth.thermal_tau / units.HOUR
            s += f" {tr:>12.5g} {tt['value'] / units.HOUR - tr:>11.3g} {(tt['value'] / units.HOUR - tr) / (tt['sigma'] / units.HOUR):>8.2f}"
        lines.append(s)
    else:
        lines.append(f"{'thermal_tau':<22} {'h':>8} {tt['value'] / units.HOUR:>12.5g} {'(held)':>10}")
    b = doc["base"]
    lines.append(f"{'base tilt E, N; heading':<22} {'arcsec':>8} "
                 + ", ".join(f"{d / units.ARCSEC:.3g} +- {s / units.ARCSEC:.2g}" for d, s in zip(b["delta"], b["sigma"])))
    for title, rows in (("in the stop attitudes of the procedure", doc["attitude_bias"]),
                        (f"in the stop attitudes of the scheme {doc['scheme_attitude_bias']['scheme']}",
                         doc["scheme_attitude_bias"]["rows"])):
        lines += ["", f"per-attitude steady gyro bias b_g + G_th u {title} (deg/h, 1-sigma)"
                  + (", truth" if truth is not None else "")]
        for row in rows:
            s = f"  {row['label']} {row['attitude']:<10} " + "  ".join(
                f"{v / units.DEG_PER_H:+.5f} +- {sg / units.DEG_PER_H:.5f}" for v, sg in zip(row["bias"], row["sigma"]))
            if "truth" in row:
                s += "   truth " + " ".join(f"{v / units.DEG_PER_H:+.5f}" for v in row["truth"])
            lines.append(s)
    r = res.residuals
    lines += ["", "residuals (whitened block sums): " + ", ".join(
        f"{k} chi2/n {v['chi2'] / max(1, v['n']):.2f}" for k, v in r.items() if k != "total")]
    n = res.noise
    lines.append("noise from the stops: ARW " + ", ".join(f"{a / units.DEG_PER_SQRT_H:.3g}" for a in n["arw"])
                 + " deg/sqrt(h); VRW " + ", ".join(f"{a / units.M_PER_S_PER_SQRT_H:.3g}" for a in n["vrw"])
                 + " m/s/sqrt(h)")
    if res.segmentation:
        from ..fit.segment import format_match
        lines += ["", f"segmentation: {len(res.segmentation)} turns found in the gyro signal, matched to the procedure",
                  format_match(res.segmentation), ""]
    if res.timing:
        t = res.timing
        lines.append(f"time stamps: {t['samples']} samples on the sample clock, {t['dropped']} dropped, jitter "
                     f"{t['jitter_rms'] * 1e3:.3g} ms rms")
    for st in res.states:
        lines.append(f"state: {st}")
    c = res.consistency
    if c:
        lines.append("consistency (chi2 of the whitened blocks against its expectation, which accounts for what "
                     "the estimates and states absorb):")
        for k, v in c["groups"].items():
            lines.append(f"  {k:<12} chi2 {v['chi2']:9.1f}  expected {v['expected']:8.1f}  range "
                         f"[{v['range'][0]:.1f}, {v['range'][1]:.1f}]  "
                         + ("ok" if v["ok"] else "WARNING" if v["ok"] is False else v.get("note", "")))
        if c["turns"]:
            zt = max(abs(t["z"]) for t in c["turns"])
            rt = max(abs(t["residual_arcsec"]) for t in c["turns"])
            lines.append(f"  turn-angle residuals: max {rt:.3g} arcsec, max |z| {zt:.2f} over {len(c['turns'])} turns")
        zmax = max((abs(p['z']) for p in c["priors"]), default=0.0)
        lines.append(f"  estimates against their priors: max |z| {zmax:.2f}; robust loss down-weighted "
                     f"{len(c['rejected'])} block(s)")
        for w in c["warnings"]:
            lines.append(f"WARNING: {w}")
    for d in res.diagnostics:
        if not d.startswith("T_th profile"):
            lines.append(f"note: {d}")
    return "\n".join(lines)
