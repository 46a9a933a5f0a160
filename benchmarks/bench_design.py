"""Benchmark: procedure design (``rins_cal.fit.design``).

    PYTHONPATH=. python benchmarks/bench_design.py [--skip-reference] [--repeat 3]

Times, in one run on this machine (wall seconds, CPU seconds of this process in brackets,
the load average beside them; best of ``--repeat``):

* a durations-only design of the 27-stop ``dwell-zyy-coil`` (one duration per stop; the
  A-criterion and the mission criterion; target < 5 s), with the CasADi information and
  IPOPT (exact gradients): *cold* (a new process's first design: the model, the CasADi
  segment functions and their derivatives built; the budget engine's moment matrix comes
  from its disk cache and is timed on its own) and *warm* (a further design in the process);
* a sequence design for a 12 h budget (gimbal, 2 G coil, mission criterion; target < 2 min),
  with whether its exchange search converged or was cut by its time limit;
* the reference: the finite-difference path this replaced (the ``optimise_durations`` of
  commit b5d2e64, taken from git history: a CasADi ``Callback`` whose derivatives are central
  differences of a bound that re-simulates the procedure at every evaluation), on the same
  27-stop A-criterion problem with the same IPOPT tolerance (1e-6) and L-BFGS Hessian; its
  own iteration cap (30) is above the 29 iterations the exact path needs, so the cap does not
  favour either. Both results are judged on the exact information. The old code had no
  sequence design: its cost for the sequence search is the number of sequences the search
  evaluated times the reference's time per criterion evaluation (a re-simulated bound),
  measured here; an extrapolation, stated as one.
"""
from __future__ import annotations

import argparse
import importlib.util
import os
import subprocess
import sys
import time
from pathlib import Path

REF_COMMIT = "b5d2e64"
SEQ_MODEL = ("gyro_bias, gyro_scale, gyro_misalign, thermal:cathode:yz, magnetic:full, accel_bias, accel_scale:yz, "
             "accel_misalign:yz")


def _reference_module():
    """The old design module from git history, importable inside the package."""
    root = Path(__file__).resolve().parents[1]
    src = subprocess.run(["git", "-C", str(root), "show", f"{REF_COMMIT}:rins_cal/fit/design.py"],
                         capture_output=True, text=True, check=True).stdout
    spec = importlib.util.spec_from_loader("rins_cal.fit._design_fd", loader=None)
    mod = importlib.util.module_from_spec(spec)
    mod.__package__ = "rins_cal.fit"
    sys.modules[spec.name] = mod
    exec(compile(src, f"{REF_COMMIT}:rins_cal/fit/design.py", "exec"), mod.__dict__)
    return mod


def _load():
    return f"load {os.getloadavg()[0]:.1f}"


def _timed(fn):
    t, c = time.perf_counter(), time.process_time()
    out = fn()
    return out, time.perf_counter() - t, time.process_time() - c


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--skip-reference", action="store_true", help="do not run the old finite-difference path")
    ap.add_argument("--repeat", type=int, default=3, help="warm repetitions (best of)")
    ap.add_argument("--reference-iterations", type=int, default=30,
                    help="IPOPT iteration cap of the reference (default its own, 30; fewer on a shared machine: the "
                         "time per iteration is then reported and extrapolated; 0: only time the reference's "
                         "criterion evaluations and count what one IPOPT iteration needs of them)")
    args = ap.parse_args(argv)
    os.environ.setdefault("XDG_CACHE_HOME", "/tmp/cache-bench-design")

    def say(msg):
        print(msg, flush=True)

    from rins_cal import units
    from rins_cal.fit import design as D
    from rins_cal.procedure import load_procedure

    p = load_procedure("dwell-zyy-coil")
    say(f"procedure {p.name}: {p.n_stops} stops, {p.duration / units.HOUR:.2f} h; machine: {os.cpu_count()} cores, "
        f"{_load()} (wall s [CPU s of this process])")
    _, w, c = _timed(lambda: D.mission_moments(None, None, 100.0))
    say(f"budget engine moment matrix (100 h, disk-cached after the first run): {w:.1f} s [{c:.1f}], {_load()}")

    def cold():
        dz = D.Design(p.estimate)
        return D.optimise_durations(p, p.estimate, kind="A", group="stop", design=dz), dz
    (r, dz), w, c = _timed(cold)
    say(f"durations-only, 27 stops, A, cold (model, segment functions and derivatives built): {w:6.2f} s [{c:.2f}], "
        f"{r.iterations} IPOPT iterations, {_load()}")
    new_a = r
    warm = {}
    for kind in ("A", "mission"):
        best = None
        for _ in range(max(1, args.repeat)):
            r, w, c = _timed(lambda: D.optimise_durations(p, p.estimate, kind=kind, group="stop", design=dz))
            if best is None or w < best[1]:
                best = (r, w, c)
        r, w, c = best
        warm[kind] = (w, c)
        say(f"durations-only, 27 stops, {kind:>7}, warm: {w:6.2f} s [{c:.2f}] (best of {args.repeat}), "
            f"{r.iterations:3d} IPOPT iterations, {r.criterion.report(r.before):.5g} -> "
            f"{r.criterion.report(r.after):.5g} {r.criterion.unit}, {_load()}")
    r, w, c = _timed(lambda: D.optimise_durations(p, p.estimate, kind="A", group="gravity", design=dz,
                                                  hessian="exact"))
    say(f"durations-only, 4 gravity groups, A, exact Hessian: {w:6.2f} s [{c:.2f}], {r.iterations} iterations, "
        f"{r.before:.5g} -> {r.after:.5g}")
    rs, w_seq, c_seq = _timed(lambda: D.design_sequence(SEQ_MODEL, fixture="gimbal", total_hours=12.0,
                                                        coil_max=2 * units.GAUSS, max_seconds=600.0))
    say(f"sequence design, 12 h, gimbal, 2 G coil, mission: {w_seq:6.1f} s [{c_seq:.1f}] "
        f"({rs.iterations} sequences evaluated, {rs.search.get('passes')} exchange passes, "
        f"{'converged' if rs.search.get('converged') else 'not converged'}"
        f"{', cut by the time limit' if rs.search.get('time_limited') else ''}; {rs.procedure.n_stops} stops, "
        f"{rs.procedure.n_turns} turns): {rs.criterion.report(rs.after):.4g} nm, {_load()}")
    if not args.skip_reference:
        old = _reference_module()
        n_ref = args.reference_iterations
        # one evaluation of the reference's criterion on the 27-stop procedure (a re-simulated bound);
        # an L-BFGS iteration with central differences needs at least 2 x 27 + 1 of them
        _, w1, c1 = _timed(lambda: [old.criterion(old.bound(p, p.estimate), "A") for _ in range(2)])
        n_ev = 2 * p.n_stops + 1
        wa, ca_ = warm["A"]
        ni = max(new_a.iterations, 1)
        say(f"reference criterion evaluation (27 stops, re-simulated bound): {w1 / 2:.2f} s [{c1 / 2:.2f}] each; "
            f"an IPOPT iteration needs >= {n_ev}: >= {n_ev * w1 / 2:.0f} s [{n_ev * c1 / 2:.0f}] per iteration, "
            f"against {wa / ni:.3f} s [{ca_ / ni:.3f}] for the exact path "
            f"(>= {(n_ev * w1 / 2) / (wa / ni):.0f}x wall, >= {(n_ev * c1 / 2) / (ca_ / ni):.0f}x CPU), {_load()}")
    if not args.skip_reference and n_ref > 0:
        ro, el, cpu = _timed(lambda: old.optimise_durations(p, p.estimate, kind="A", group="stop", max_iter=n_ref))
        cr = D.make_criterion(dz, "A")
        v = cr.value(D._inv(dz.info(D.structure_of(ro.procedure))))
        it = max(ro.iterations, 1)
        say(f"reference (finite differences of a re-simulated bound, {REF_COMMIT}), 27 stops, A, cap {n_ref} "
            f"iterations: {el:6.1f} s [{cpu:.1f}], {ro.iterations} iterations ({el / it:.1f} s [{cpu / it:.1f}] each), "
            f"{_load()}; on the exact information {cr.value(D._inv(dz.info(D.structure_of(p)))):.6g} -> {v:.6g} "
            f"(exact path: {new_a.after:.6g})")
        say(f"reference / exact path (warm A): {el / wa:.0f}x wall, {cpu / ca_:.0f}x CPU as run; per IPOPT iteration "
            f"{(el / it) / (wa / ni):.0f}x wall, {(cpu / it) / (ca_ / ni):.0f}x CPU; the reference to the exact path's "
            f"{ni} iterations: about {ni * el / it:.0f} s [{ni * cpu / it:.0f}] (extrapolated)")
    if not args.skip_reference:
        # one criterion evaluation of the old path on a sequence (a re-simulated bound)
        q = rs.procedure
        _, w1, c1 = _timed(lambda: [old.criterion(old.bound(q, SEQ_MODEL), "A") for _ in range(2)])
        say(f"reference criterion evaluation on the designed 12 h sequence: {w1 / 2:.2f} s [{c1 / 2:.2f}] each; "
            f"x {rs.iterations} sequences = {rs.iterations * w1 / 2 / 60:.0f} min [{rs.iterations * c1 / 2 / 60:.0f}] "
            f"for the search by the old path (extrapolated), against {w_seq:.0f} s [{c_seq:.0f}] measured, {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
