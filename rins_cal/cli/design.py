"""``rins-cal design``: compare calibration procedures on the navigation error they leave,
optimise their stop durations and coil fields, or design the attitude sequence itself
(CasADi/IPOPT on the exact information of the fit's model, see :mod:`rins_cal.fit.design`)."""
from __future__ import annotations

import argparse
import math

import numpy as np

from .. import units
from ..config import InputError
from .common import Progress, check_output


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("design", help="calibration procedure design: mission error after calibration, durations, "
                                      "coil fields, attitude sequences",
                       description="Print, for each procedure, the criterion (by default the mission's 100 h TRMS "
                                   "after calibration, from the design's information and the budget engine's exact "
                                   "moment matrix) and the Cramer-Rao bound of the main terms; with --optimise "
                                   "choose the stop durations (and with --coil-max the coil fields) of the first "
                                   "procedure; with --sequence design the attitudes and coil settings too.")
    p.add_argument("procedures", nargs="*", help="procedure presets or TOML files")
    p.add_argument("--model", default="default",
                   help="terms to estimate (default: each procedure's own; with --sequence: the dwell-zyy(-coil) model)")
    p.add_argument("--criterion", default="mission", choices=("mission", "A", "D", "bias"),
                   help="mission: 100 h TRMS after calibration (default); A: mean (sigma/magnitude)^2; D: log det; "
                        "bias: per-attitude bias variance")
    p.add_argument("--terms", help="comma-separated terms or coordinates the criterion covers (default: all)")
    p.add_argument("--scheme", help="mission navigation scheme of the mission criterion (default: the scenario's)")
    p.add_argument("--extra-trms", type=float, default=0.0,
                   help="an additive TRMS, nm, of sources outside the calibration model (e.g. repeatability), "
                        "added in quadrature")
    p.add_argument("--alignment", type=float, metavar="HOURS",
                   help="mission criterion after calibration *and* a static fine alignment of HOURS in the "
                        "mission's start attitude (the residual east gyro error limits heading, the accelerometer "
                        "errors tilt); default: after calibration, initial attitude exact")
    p.add_argument("--optimise", action="store_true", help="optimise the stop durations of the first procedure")
    p.add_argument("--sequence", action="store_true",
                   help="design the attitude sequence (and coil settings); procedures given compete as seeds")
    p.add_argument("--fixture", default="gimbal", choices=("gimbal", "turntable"), help="with --sequence")
    p.add_argument("--attitudes", help="with --sequence: candidate attitudes, e.g. 'E N U; -E -N U; E -U N' "
                                       "(default: every attitude the fixture reaches)")
    p.add_argument("--stops", type=int, help="with --sequence: number of stops (default: one per 40 min)")
    p.add_argument("--max-turns", type=int, help="with --sequence: most turns allowed")
    p.add_argument("--hours", type=float, help="total time of the designed procedure (default: unchanged; "
                                               "--sequence: 12)")
    p.add_argument("--group", default="gravity", choices=("gravity", "stop", "all"),
                   help="stops sharing one duration: those of one gravity direction (default), each, all")
    p.add_argument("--min-stop", type=float, default=10.0, help="shortest stop, minutes (default 10)")
    p.add_argument("--coil-max", type=float,
                   help="design the coil field of every stop within +-this, gauss per base axis (default: keep)")
    p.add_argument("--hessian", default="auto", choices=("auto", "exact", "lbfgs"),
                   help="IPOPT Hessian: exact (AD), L-BFGS on exact gradients, or auto (exact for few variables)")
    p.add_argument("--steps", action="store_true", help="print the designed procedure as a step list")
    p.add_argument("-o", "--output", help="write the designed procedure (TOML, for simulate --procedure and fit)")
    p.add_argument("--force", action="store_true", help="replace an existing output file")
    return p


def _fmt(x, w=8, prec=3):
    return f"{'-':>{w}}" if x is None or not math.isfinite(x) else f"{x:{w}.{prec}f}"


def _row(name, b, crit_value, unit_w=10):
    sig = np.sqrt(np.diag(b.cov))
    worst = int(np.argmax(sig))

    def get(n):
        return sig[b.names.index(n)] if n in b.names else None

    mag = [s for n, s in zip(b.names, sig) if n.startswith("magnetic.")]
    return (f"{name:<28} {b.hours:6.2f} {crit_value:{unit_w}.4g} {np.sqrt(b.scheme_bias_var).max() / units.DEG_PER_H:10.5f} "
            f"{_fmt(get('thermal.xy'))} {_fmt(get('thermal.yz'))} {_fmt(get('thermal_tau'))} "
            f"{_fmt(max(mag) if mag else None)}   {b.names[worst]} {sig[worst]:.3f}")


def _attitudes(text):
    from ..procedure import parse_attitude
    out = []
    for part in text.split(";"):
        part = part.strip()
        if not part:
            continue
        try:
            out.append(parse_attitude(part))
        except ValueError as exc:
            raise InputError(str(exc), key="--attitudes", fix="write e.g. --attitudes 'E N U; -E -N U'") from None
    if not out:
        raise InputError("no attitude given", key="--attitudes")
    return out


_SEQ_MODEL = "gyro_bias, gyro_scale, gyro_misalign, thermal:cathode:yz, accel_bias, accel_scale:yz, accel_misalign:yz"
_SEQ_MODEL_COIL = ("gyro_bias, gyro_scale, gyro_misalign, thermal:cathode:yz, magnetic:full, accel_bias, "
                   "accel_scale:yz, accel_misalign:yz")


def run(args) -> int:
    from ..fit.design import (Design, bound, design_sequence, make_criterion, optimise_durations, procedure_toml,
                              step_list, structure_of, _inv)
    from ..procedure import load_procedure

    if args.output:
        check_output(args.output, args.force)
    if args.hours is not None and not (args.hours > 0 and math.isfinite(args.hours)):
        raise InputError(f"--hours must be positive, got {args.hours}", key="--hours")
    if not (args.min_stop > 0 and math.isfinite(args.min_stop)):
        raise InputError(f"--min-stop must be positive, got {args.min_stop}", key="--min-stop",
                         fix="give the shortest stop in minutes, e.g. --min-stop 10")
    if args.coil_max is not None and not (args.coil_max > 0 and math.isfinite(args.coil_max)):
        raise InputError(f"--coil-max must be positive, got {args.coil_max}", key="--coil-max",
                         fix="give the largest coil field per axis in gauss, e.g. --coil-max 2")
    if args.alignment is not None and not (args.alignment > 0 and math.isfinite(args.alignment)):
        raise InputError(f"--alignment must be positive, got {args.alignment}", key="--alignment",
                         fix="give the fine alignment's duration in hours, e.g. --alignment 1")
    if args.alignment is not None and args.criterion != "mission":
        raise InputError(f"--alignment applies to the mission criterion, not --criterion {args.criterion}",
                         key="--alignment", fix="drop --alignment or use --criterion mission")
    if args.extra_trms < 0:
        raise InputError(f"--extra-trms must be >= 0, got {args.extra_trms}", key="--extra-trms")
    if not args.procedures and not args.sequence:
        raise InputError("give procedures to compare, or --sequence to design one", key="procedures",
                         fix="e.g. rins-cal design dwell-zyy-coil jo2023-16-long")
    if args.optimise and not args.procedures:
        raise InputError("--optimise needs a procedure whose durations it designs", key="procedures")
    coil_max = (args.coil_max or 0.0) * units.GAUSS
    procs = [load_procedure(p) for p in args.procedures]
    terms = tuple(t.strip() for t in args.terms.split(",") if t.strip()) if args.terms else None
    extra_ms = (args.extra_trms * units.NM) ** 2
    kw = dict(kind=args.criterion, terms=terms, scheme=args.scheme, extra_ms=extra_ms, alignment_hours=args.alignment)

    def crit_for(dz):
        return make_criterion(dz, args.criterion, terms, scheme=args.scheme, extra_ms=extra_ms,
                              alignment_hours=args.alignment, progress=Progress("budget engine: mission moment matrix"))

    rows = []
    crit = None
    for p in procs:
        model = p.estimate if args.model == "default" else args.model
        dz = Design(model)
        cr = crit_for(dz)
        crit = crit or cr
        v = cr.report(cr.value(_inv(dz.info(structure_of(p)))))
        rows.append((p.name, bound(p, model, design=dz), v))
    label = crit.label if crit else ""
    head = (f"{'procedure':<28} {'hours':>6} {args.criterion:>10} {'bias sig':>10} {'G_xy':>8} {'G_yz':>8} "
            f"{'log T':>8} {'S_m max':>8}   worst term (sigma / magnitude)")

    def print_head(cr):
        print(f"criterion: {cr.label}{' [' + cr.unit + ']' if cr.unit else ''}; Cramer-Rao bound at the paper's "
              f"magnitudes (bias sig: worst per-attitude steady bias in the 16-position attitudes, deg/h; other "
              f"columns sigma / magnitude; '-': not estimated)")
        print(head)
        print("-" * len(head))

    if rows:
        print_head(crit)
        for name, b, v in rows:
            print(_row(name, b, v))
    res = None
    if args.optimise:
        p = procs[0]
        model = p.estimate if args.model == "default" else args.model
        prog = Progress(f"IPOPT ({args.criterion})")
        res = optimise_durations(p, model, total_hours=args.hours, group=args.group,
                                 min_stop=args.min_stop * units.MINUTE, coil_max=coil_max,
                                 hessian=args.hessian, progress=lambda k, v: prog(min(k, 99), 100), **kw)
        prog(100, 100)
        print(_row(res.procedure.name, bound(res.procedure, "", design=res.design), res.criterion.report(res.after)))
        print(f"\n{res.criterion.label}: {res.criterion.report(res.before):.4g} -> {res.criterion.report(res.after):.4g} "
              f"{res.criterion.unit} ({res.iterations} IPOPT iterations, {res.seconds:.1f} s)")
        groups = []
        for d in res.durations:
            if not groups or abs(groups[-1][0] - d) > 1.0:
                groups.append([d, 1])
            else:
                groups[-1][1] += 1
        print("stop durations: " + ", ".join(f"{n} x {d / units.MINUTE:.1f} min" for d, n in groups))
    if args.sequence:
        model = args.model
        if model == "default":
            model = _SEQ_MODEL_COIL if coil_max > 0 else _SEQ_MODEL
        prog = Progress("sequence search")
        res = design_sequence(model, fixture=args.fixture, total_hours=args.hours or 12.0, n_stops=args.stops,
                              attitudes=_attitudes(args.attitudes) if args.attitudes else None,
                              coil_max=coil_max, min_stop=args.min_stop * units.MINUTE,
                              max_turns=args.max_turns, progress=lambda k, n, v: prog(k, n),
                              seeds=[q for q in procs if q.fixture == args.fixture or args.fixture == "turntable"],
                              **kw)
        prog(1, 1)
        if not rows:
            print_head(res.criterion)
        print(_row(res.procedure.name, bound(res.procedure, "", design=res.design), res.criterion.report(res.after)))
        print(f"\n{res.criterion.label}: {res.criterion.report(res.after):.4g} {res.criterion.unit} "
              f"({res.procedure.n_stops} stops, {res.procedure.n_turns} turns, {res.procedure.duration / units.HOUR:.2f} h; "
              f"{res.iterations} sequences evaluated, {res.seconds:.1f} s)")
    if res is not None:
        if args.steps:
            print()
            print(step_list(res.procedure))
        if args.output:
            from ..outputs import atomic_write_text
            out = atomic_write_text(args.output, procedure_toml(res.procedure))
            print(f"wrote {out}")
    return 0
