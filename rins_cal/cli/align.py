"""``rins-cal align``: coarse and Kalman fine alignment of a static or moored RINS dataset."""
from __future__ import annotations

import argparse
import json
import math
import re
import sys

import numpy as np

from .. import units
from ..config import InputError
from .common import Progress, check_output


#: RMS of the standardised innovations above which the filter is reported inconsistent
_INNOVATION_LIMIT = 3.0


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("align", help="align a static or moored RINS dataset (coarse + Kalman fine alignment)",
                       description="Estimate the attitude of the static vehicle from a dataset: levelling and "
                                   "gyrocompassing, then a Kalman filter (filterpy) on zero-velocity updates that "
                                   "also estimates the gyro and accelerometer biases, using the known gimbal "
                                   "attitude while the IMU turns. Prints roll, pitch, heading with 1-sigma (and the "
                                   "error against the truth when the dataset has one); -o writes the aligned state "
                                   "(attitude, covariance, time) that starts a navigation run.")
    p.add_argument("dataset", help="dataset file (.npz) written by rins-cal simulate")
    p.add_argument("--duration", help="alignment time from the start of the data, with a unit: '1 h', '30 min', "
                                      "'900 s' (default: all the data)")
    p.add_argument("--block", default="1 s", help="filter step: predict and update once a block (default '1 s')")
    p.add_argument("--coarse", help="coarse alignment window (default '60 s' static, '300 s' on a moored base)")
    p.add_argument("--coarse-method", choices=("auto", "static", "inertial"), default="auto",
                   help="coarse alignment: levelling and gyrocompassing ('static'), the inertial-frame "
                        "apparent-gravity method that tolerates sway ('inertial'), or 'auto' (inertial on a "
                        "moored base or when the base rate shows sway; default)")
    p.add_argument("--motion", help="the base motion (moored ship: TOML file or preset) for the lever arm and the "
                                    "wave model of the fine filter; default the motion in the dataset's metadata")
    p.add_argument("--measurement", choices=("velocity", "position"), default="velocity",
                   help="on a moored base: the mooring's zero mean velocity ('velocity', default) or the mooring "
                        "point's position ('position'), each with the lever arm and the wave motion as states")
    p.add_argument("--mooring-sigma", default="0.01 m",
                   help="1-sigma of the mooring point's position for --measurement position (default '0.01 m')")
    p.add_argument("--scenario", default="jo2023",
                   help="scenario whose [errors] table gives the filter's priors and noise densities; terms that "
                        "are not states are folded into those that absorb them (default jo2023; the dataset's "
                        "truth is never used by the filter)")
    for opt, dim, ex in (("gyro-bias", "rate", "0.01 deg/h"), ("accel-bias", "acceleration", "50 ug"),
                         ("gyro-arw", "angle random walk", "0.001 deg/sqrt(h)"),
                         ("accel-vrw", "velocity random walk", "10 ug/sqrt(Hz)")):
        p.add_argument(f"--{opt}", metavar="QTY", help=f"override the filter's {opt.replace('-', ' ')} (1-sigma or "
                                                        f"density) with a unit, e.g. '{ex}'")
    p.add_argument("--model", choices=("auto", "bias", "systematic"), default="auto",
                   help="filter states: 'bias' (attitude, velocity, gyro and accelerometer bias: 12), 'systematic' "
                        "(also the scale factors and misalignments, 30, observable only while the IMU turns), "
                        "'auto' (systematic when the gimbal turns during the alignment and the scenario gives "
                        "scale-factor or misalignment magnitudes; default)")
    p.add_argument("--zupt-sigma", default="1e-5", help="1-sigma of a zero-velocity measurement, m/s (default 1e-5)")
    p.add_argument("-o", "--output", help="write the aligned state (JSON) here")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    p.add_argument("--json", action="store_true", help="print the result as JSON instead of a table")
    return p


def _time(text: str, key: str) -> float:
    m = re.fullmatch(r"\s*([0-9.eE+-]+)\s*([a-z]+)\s*", str(text))
    if not m:
        raise InputError(f"{text!r} is not a time with a unit", key=key, fix="write e.g. '1 h', '30 min' or '900 s'")
    try:
        value = units.parse_quantity(f"{m.group(1)} {m.group(2)}", "time")
    except ValueError as exc:
        raise InputError(str(exc), key=key, fix="write e.g. '1 h', '30 min' or '900 s'") from None
    if not (value > 0 and math.isfinite(value)):
        raise InputError(f"{text!r} must be positive", key=key)
    return value


def run(args) -> int:
    from ..dataset import read_dataset
    from ..rotation import quat_to_mat
    from ..scenario import load_scenario

    from alignment import FilterModel, align, hpr_from_mat, phi_between
    from alignment.state import aligned_state, write_aligned_state

    duration = _time(args.duration, "--duration") if args.duration else None
    block = _time(args.block, "--block")
    coarse = _time(args.coarse, "--coarse") if args.coarse else None
    try:
        zupt = float(args.zupt_sigma)
    except ValueError:
        raise InputError(f"--zupt-sigma {args.zupt_sigma!r} is not a number of m/s", key="--zupt-sigma") from None
    if not zupt > 0:
        raise InputError("--zupt-sigma must be positive", key="--zupt-sigma")
    try:
        mooring_sigma = units.parse_quantity(args.mooring_sigma, "length")
    except ValueError as exc:
        raise InputError(str(exc), key="--mooring-sigma", fix="give a length with a unit, e.g. '0.01 m'") from None
    if not mooring_sigma > 0:
        raise InputError("--mooring-sigma must be positive", key="--mooring-sigma", fix="e.g. '0.01 m'")
    out = None
    if args.output:
        out = check_output(args.output, args.force)
    data = read_dataset(args.dataset)
    motion = None
    if args.motion:
        from ..moored import load_motion
        motion = load_motion(args.motion)
    table = load_scenario(args.scenario).errors
    over = {}
    for opt, field, dim in (("gyro_bias", "gyro_bias", "rate"), ("accel_bias", "accel_bias", "acceleration"),
                            ("gyro_arw", "gyro_arw", "angle random walk"),
                            ("accel_vrw", "accel_vrw", "velocity random walk")):
        text = getattr(args, opt)
        if text is not None:
            try:
                over[field] = units.parse_quantity(text, dim)
            except ValueError as exc:
                raise InputError(str(exc), key="--" + opt.replace("_", "-")) from None
            if over[field] < 0:
                raise InputError(f"{text!r} must not be negative", key="--" + opt.replace("_", "-"))
    seg = data.meta.get("segments") or {}
    t_end = data.n / data.rate_hz if duration is None else duration
    turning = any(k == 1 and t0 < t_end for k, t0 in zip(seg.get("kind", []), seg.get("t0", [])))
    has_sys = any(getattr(table, f) > 0 for f in ("gyro_scale", "gyro_misalign", "accel_scale", "accel_misalign"))
    if args.model == "systematic" and not has_sys:
        raise InputError(f"scenario {args.scenario!r} gives no scale-factor or misalignment magnitudes to estimate",
                         key="--model", fix="use --model bias, or a scenario whose [errors] has them")
    systematic = args.model == "systematic" or (args.model == "auto" and turning and has_sys)
    model = FilterModel.from_table(table, systematic=systematic, fold=True, zupt_sigma=zupt, **over)
    res = align(data, model, duration=duration, block=block, coarse_time=coarse, source=args.dataset,
                motion=motion, coarse_method=args.coarse_method, measurement=args.measurement,
                mooring_sigma=mooring_sigma,
                progress=Progress("align", enabled=None if not args.json else False))
    hpr = res.hpr
    cov = res.hpr_cov
    sig = np.sqrt(np.diag(cov))
    sig_phi = np.sqrt(np.diag(res.cov_phi))
    truth = data.meta.get("truth") or {}
    err_hpr = err_phi = None
    if "mat_nb" in truth:
        k = res.sample_index[-1]
        c_true = quat_to_mat(data.q_ns[k])
        err_phi = phi_between(res.mat_ns, c_true)
        # the true base attitude at the end (on a moored base it sways about truth["mat_nb"])
        mat_nb_true = c_true @ res.mat_bs_end.T if res.wave is not None else np.array(truth["mat_nb"], float)
        d = hpr - hpr_from_mat(mat_nb_true)
        d[0] = (d[0] + math.pi) % (2 * math.pi) - math.pi
        err_hpr = d
    source = {"dataset": str(args.dataset), "alignment_time": res.duration, "block": res.block,
              "coarse_time": res.coarse.duration, "scheme": (data.meta.get("scheme") or {}).get("name"),
              "filter": model.to_dict(), "scenario": args.scenario}
    state = aligned_state(res, source)
    y = res.innovation
    summary = {
        "dataset": str(args.dataset), "alignment_time_s": res.duration, "rate_hz": data.rate_hz, "block_s": res.block,
        "scheme": source["scheme"], "states": list(res.state_names),
        "attitude": {name: {"estimate_rad": float(hpr[i]), "sigma_rad": float(sig[i]),
                            "error_rad": None if err_hpr is None else float(err_hpr[i])}
                     for i, name in enumerate(("heading", "pitch", "roll"))},
        "phi_sigma_rad": sig_phi.tolist(), "phi_error_rad": None if err_phi is None else err_phi.tolist(),
        "coarse_hpr_rad": res.coarse.hpr.tolist(),
        "gyro_bias_rad_s": res.gyro_bias[-1].tolist(), "gyro_bias_sigma_rad_s": res.sigma[-1, 6:9].tolist(),
        "accel_bias_m_s2": res.accel_bias[-1].tolist(), "accel_bias_sigma_m_s2": res.sigma[-1, 9:12].tolist(),
        "innovations": {"mean": y.mean(axis=0).tolist(), "rms": np.sqrt((y ** 2).mean(axis=0)).tolist(),
                        "consistent": bool(np.all(np.sqrt((y ** 2).mean(axis=0)) < _INNOVATION_LIMIT))},
        "gyro_matrix": res.gyro_matrix.tolist(), "accel_matrix": res.accel_matrix.tolist(),
        "q_ns": res.q_ns[-1].tolist(), "time_s": res.duration,
        "output": None if out is None else str(out),
    }
    if out is not None:
        write_aligned_state(out, state, overwrite=args.force)
    if args.json:
        json.dump(summary, sys.stdout, indent=1)
        sys.stdout.write("\n")
        return 0
    w = sys.stdout.write
    w(f"alignment of {args.dataset}: {res.duration:g} s ({res.duration / units.HOUR:.3g} h) at {data.rate_hz:g} Hz, "
      f"scheme {source['scheme']}, filter step {res.block:g} s, {len(res.time)} updates, {model.n_states} states "
      f"({'biases' + (' + ' + ', '.join(model.systematic) if model.systematic else '')})\n")
    ch = res.coarse.hpr
    w(f"coarse ({res.coarse.method}, {res.coarse.duration:g} s): heading {ch[0] / units.DEG:.4f} deg, pitch {ch[1] / units.DEG:.4f} deg, "
      f"roll {ch[2] / units.DEG:.4f} deg\n")
    w(f"{'':10s}{'estimate [deg]':>16s}{'1-sigma [mil]':>15s}" + (f"{'error [mil]':>14s}" if err_hpr is not None else "")
      + "\n")
    for i, name in enumerate(("heading", "pitch", "roll")):
        line = f"{name:10s}{hpr[i] / units.DEG:16.6f}{sig[i] / units.MIL:15.4f}"
        if err_hpr is not None:
            line += f"{err_hpr[i] / units.MIL:14.4f}"
        w(line + "\n")
    w("phi E, N, U 1-sigma [mil]: " + ", ".join(f"{s / units.MIL:.4f}" for s in sig_phi))
    if err_phi is not None:
        w("; error [mil]: " + ", ".join(f"{e / units.MIL:.4f}" for e in err_phi))
    w("\n")
    bg = res.gyro_bias[-1] / units.DEG_PER_H
    sg = res.sigma[-1, 6:9] / units.DEG_PER_H
    ba = res.accel_bias[-1] / units.UG
    sa = res.sigma[-1, 9:12] / units.UG
    w("gyro bias x, y, z [deg/h]: " + ", ".join(f"{b:+.5f} +- {s:.5f}" for b, s in zip(bg, sg)) + "\n")
    w("accel bias x, y, z [ug]:   " + ", ".join(f"{b:+.3f} +- {s:.3f}" for b, s in zip(ba, sa)) + "\n")
    if "errors" in truth:
        tg = np.array(truth["errors"]["gyro_bias"]) / units.DEG_PER_H
        ta = np.array(truth["errors"]["accel_bias"]) / units.UG
        w("  truth gyro bias [deg/h]: " + ", ".join(f"{b:+.5f}" for b in tg)
          + ";  accel bias [ug]: " + ", ".join(f"{b:+.2f}" for b in ta) + "\n")
    w("standardised innovations E, N, U: rms " + ", ".join(f"{v:.3f}" for v in summary["innovations"]["rms"]) + "\n")
    if model.systematic:
        kg = np.diag(res.gyro_matrix) / units.PPM
        ka = np.diag(res.accel_matrix) / units.PPM
        w("gyro scale factor x, y, z [ppm]: " + ", ".join(f"{v:+.2f}" for v in kg)
          + ";  accel scale factor [ppm]: " + ", ".join(f"{v:+.2f}" for v in ka) + "\n")
        if "errors" in truth:
            w("  truth [ppm]: gyro " + ", ".join(f"{v / units.PPM:+.2f}" for v in truth["errors"]["gyro_scale"])
              + ";  accel " + ", ".join(f"{v / units.PPM:+.2f}" for v in truth["errors"]["accel_scale"]) + "\n")
    if not summary["innovations"]["consistent"]:
        w(f"warning: standardised innovations have an RMS above {_INNOVATION_LIMIT:g} (1 for a consistent filter): the "
          "data has errors the filter does not model (with rotation: gyro scale factor and misalignment during the "
          "turns; calibrate first, rins-cal fit), or its noise options are too small; the 1-sigma above is then "
          "optimistic\n")
    if out is not None:
        w(f"wrote {out}: aligned state at t = {res.duration:g} s (q_ns, covariance)\n")
    return 0
