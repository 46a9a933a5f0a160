"""Regenerate ``docs/procedure-design.md`` and its figure: ``python -m rins_cal.fit.design_doc``.

Every number and the trade-off figure come from :mod:`rins_cal.fit.design` at the commit
that ships them (``--quick`` for a smaller run while developing; ``--write-preset`` rewrites
the 64-position preset from its construction rule).
"""
from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

from .. import units
from ..procedure import load_procedure
from ..rotation import AXES, axis_rotation
from ..scheme import _snap
from . import design as D

SHIPPED = ("classic-18", "jo2023-16-long", "dwell-zyy", "dwell-zyy-coil", "multi-64")
HOURS = (2, 4, 8, 12, 18, 24)
CAL_SOURCES = ("gyro_bias", "gyro_scale", "gyro_misalign", "thermal", "accel_bias", "accel_scale", "accel_misalign")
MODEL_EARTH = "gyro_bias, gyro_scale, gyro_misalign, thermal:cathode:yz, accel_bias, accel_scale:yz, accel_misalign:yz"
MODEL_COIL = ("gyro_bias, gyro_scale, gyro_misalign, thermal:cathode:yz, magnetic:full, accel_bias, accel_scale:yz, "
              "accel_misalign:yz")


def multi64():
    """The 64-position sequence: (three 90 deg outer turns, one 90 deg inner turn) x 16, the
    outer turns' sense reversed every 16 positions."""
    m = np.eye(3)
    stops = [(m, np.zeros(3), 600.0)]
    for k in range(1, 64):
        c = (k - 1) // 16
        if k % 4 == 0:
            m = _snap(m @ axis_rotation(AXES["E"], math.radians(90)))
        else:
            m = _snap(axis_rotation(AXES["U"], math.radians(90 if c % 2 == 0 else -90)) @ m)
        stops.append((m, np.zeros(3), 600.0))
    return D.sequence_procedure("multi-64", "gimbal", np.eye(3), stops, 6 * units.DEG, MODEL_EARTH)


def scaled(p, hours, min_stop=60.0):
    """``p`` with every stop scaled to fill ``hours`` (None if the turns leave too little)."""
    st = D.structure_of(p)
    budget = hours * units.HOUR - st.turn_time
    if budget < min_stop * st.n_stops:
        return None
    return D.with_durations(p, st.durations * budget / st.durations.sum())


_DESIGNS: dict = {}


def _design(model):
    if model not in _DESIGNS:
        _DESIGNS[model] = D.Design(model)
    return _DESIGNS[model]


def value(p, model=None, terms=None, alignment_hours=None):
    dz = _design(model or p.estimate)
    cr = D.make_criterion(dz, "mission", terms, alignment_hours=alignment_hours)
    return cr.report(cr.value(D._inv(dz.info(D.structure_of(p)))))


ALIGN_H = 1.0


def alignment_table(rows, log=print):
    """Each shipped procedure (its own time) and the 12 h designs: the 100 h TRMS after
    calibration, and after calibration and a static alignment of ALIGN_H."""
    out = []
    for name in SHIPPED:
        p = load_procedure(name)
        out.append((name, p.duration / units.HOUR, value(p), value(p, alignment_hours=ALIGN_H)))
    for label, pts in rows.items():
        for pt in pts:
            if label.startswith("designed") and pt[0] == 12:
                q = pt[3]
                out.append((f"{label}, 12 h", q.duration / units.HOUR, value(q), value(q, alignment_hours=ALIGN_H)))
    log("  after alignment: done")
    return out


def sequences(rows, designs):
    """The 12 h designs with the 2 G coil on the gimbal (from the trade-off) and on the
    turntable (24 attitudes), mission criterion."""
    return {"gimbal": designs[("gimbal", 12, "designed (gimbal, 2 G coil)")][2],
            "turntable": designs[("turntable", 12, "designed (turntable, 2 G coil)")][2]}


_UP = {"+x": "C0", "-x": "C9", "+y": "C1", "-y": "C3", "+z": "C2", "-z": "C4"}


def _up_axis(mat_bs):
    """Which IMU axis points up (mat_bs = columns of the IMU axes in the base frame)."""
    k = int(np.argmax(np.abs(mat_bs[2])))
    return ("+" if mat_bs[2, k] > 0 else "-") + "xyz"[k]


def sequence_figure(seqs, path):
    """One timeline per fixture: a bar per stop (colour: the IMU axis pointing up; label:
    the attitude, x y z axes of the IMU in E N U), the coil field above it, turns as gaps."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch
    from ..procedure import format_attitude
    fig, axes = plt.subplots(len(seqs), 1, figsize=(13, 2.9 * len(seqs)), squeeze=False)
    for ax, (fixture, p) in zip(axes[:, 0], seqs.items()):
        t = 0.0
        for s, mat in zip(p.steps, p.attitudes()):
            if s.kind == 0:
                h0, h = t / units.HOUR, s.duration / units.HOUR
                ax.barh(0, h, left=h0, height=0.8, color=_UP[_up_axis(mat)], edgecolor="k", lw=0.6)
                ax.text(h0 + h / 2, 0, format_attitude(mat), rotation=90, ha="center", va="center", fontsize=7)
                if any(s.field_b):
                    f = np.asarray(s.field_b) / units.GAUSS
                    ax.text(h0 + h / 2, 0.45, " ".join(f"{v:+.1f}" for v in f), rotation=90, ha="center",
                            va="bottom", fontsize=6.5, color="0.2")
            t += s.duration
        ax.set_xlim(0, t / units.HOUR)
        ax.set_ylim(-0.5, 1.6)
        ax.set_yticks([])
        ax.set_xlabel("time [h]")
        ax.set_title(f"{fixture}: {p.n_stops} stops, {p.n_turns} turns, {p.duration / units.HOUR:.2f} h "
                     f"(in the bars: IMU x y z axes in E N U; above: coil field E N U, G)", fontsize=9)
        ax.grid(True, axis="x", alpha=0.3)
    handles = [Patch(color=c, label=f"IMU {k} up") for k, c in _UP.items()]
    fig.legend(handles=handles, loc="lower center", ncol=6, fontsize=8, frameon=False)
    fig.suptitle("Designed 12 h attitude sequences with a 2 G coil (mission criterion, jo2023-16 scheme, 100 h)",
                 fontsize=11)
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


MC_JSON = "procedure-design-mc.json"


DESIGNED = (("designed (gimbal, Earth field)", 0.0, MODEL_EARTH),
            ("designed (gimbal, 2 G coil)", 2 * units.GAUSS, MODEL_COIL))


def _design_point(fixture, h, coil, model, n_stops, cpu_cap):
    """One sequence design (a worker process's task): (criterion [nm], calibrated sources
    only [nm], procedure, search state, CPU seconds)."""
    c0 = time.process_time()
    r = D.design_sequence(model, fixture=fixture, total_hours=h, coil_max=coil, n_stops=n_stops,
                          max_seconds=1e9, max_cpu_seconds=cpu_cap, passes=2,
                          seeds=[load_procedure(n) for n in SHIPPED])      # (those the fixture can run)
    return (r.criterion.report(r.after), value(r.procedure, model, CAL_SOURCES), r.procedure, r.search,
            time.process_time() - c0)


def run_designs(hours, quick=False, log=print, workers=2):
    """The trade-off designs (gimbal, Earth field and 2 G coil, at each of ``hours``) and the
    12 h turntable design with the coil, in ``workers`` processes (the results do not depend
    on the scheduling: every design is capped in its own CPU seconds)."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor
    jobs = {("turntable", 12, "designed (turntable, 2 G coil)"):
            ("turntable", 12.0, 2 * units.GAUSS, MODEL_COIL, 18, 20 if quick else 60)}
    for label, coil, model in DESIGNED:
        for h in hours:
            jobs[("gimbal", h, label)] = ("gimbal", float(h), coil, model,
                                          max(8, min(int(round(h * 1.5)), 12 if quick else 24)), 10 if quick else 25)
    out = {}
    with ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn")) as ex:
        futs = {k: ex.submit(_design_point, *a) for k, a in jobs.items()}
        for k, f in futs.items():
            out[k] = f.result()
            log(f"  {k[2]} {k[1]} h: {out[k][0]:.3f} nm ({out[k][4]:.0f} CPU s, search {out[k][3]})")
    return out


def tradeoff(hours, quick=False, log=print, designs=None):
    designs = run_designs(hours, quick, log) if designs is None else designs
    rows = {}
    for name in SHIPPED:
        p = load_procedure(name)
        rows[name] = [(h, value(q), value(q, terms=CAL_SOURCES)) if (q := scaled(p, h)) else (h, None, None)
                      for h in hours]
        log(f"  {name}: done")
    for label, coil, model in DESIGNED:
        rows[label] = [(h,) + designs[("gimbal", h, label)][:3] for h in hours]
    return rows, designs


def separability(log=print):
    """The 16-position procedure with the vertical columns of S_m and G_th both estimated."""
    model = "gyro_bias, gyro_scale:xz, gyro_misalign:xz, thermal:z, magnetic:full, accel_bias, accel_scale:yz, accel_misalign:yz"
    p = load_procedure("jo2023-16-long")
    dz = D.Design(model)
    names = dz.coords.names

    def study(q):
        """worst sigma of the vertical (z-input) columns of S_m and of G_th, and the
        correlation of their zz entries"""
        P = D._inv(dz.info(D.structure_of(q)))
        mi = [names.index(f"magnetic.{a}z") for a in "xyz"]
        ti = [names.index(f"thermal.{a}z") for a in "xyz"]
        i, j = names.index("magnetic.zz"), names.index("thermal.zz")
        return (max(math.sqrt(P[k, k]) for k in mi), max(math.sqrt(P[k, k]) for k in ti),
                P[i, j] / math.sqrt(P[i, i] * P[j, j]))

    base = study(p)
    best_coil = None
    for k in range(p.n_stops):
        for c in D.coil_options(2 * units.GAUSS)[1:]:
            coils = D.structure_of(p).coils.copy()
            coils[k] = c
            q = D.with_durations(p, D.structure_of(p).durations, coils)
            s = study(q)
            if best_coil is None or max(s[:2]) < max(best_coil[0][:2]):
                best_coil = (s, k, c)
    best_att = None
    for m in D.reachable_attitudes("gimbal"):
        q = D.sequence_procedure("x", "gimbal", np.eye(3), [(a, np.zeros(3), s.duration) for s, a in
                                                               zip(p.steps, p.attitudes()) if s.kind == 0]
                                 + [(m, np.zeros(3), 40 * units.MINUTE)], 6 * units.DEG, model)
        s = study(q)
        if best_att is None or max(s[:2]) < max(best_att[0][:2]):
            best_att = (s, m, q)
    log("  separability: done")
    # Earth field only: how long for 10 % on every magnetic diagonal entry
    earth = []
    mag_model = MODEL_EARTH + ", magnetic:per-axis"
    for name in ("jo2023-16-long", "dwell-zyy", "multi-64"):
        q = load_procedure(name)
        dq = D.Design(mag_model)
        P = D._inv(dq.info(D.structure_of(q)))
        idx = [dq.coords.names.index(f"magnetic.{a}{a}") for a in "xyz"]
        worst = max(math.sqrt(P[i, i]) for i in idx)
        # repeating the procedure n times multiplies the information by about n
        need = q.duration / units.HOUR * (worst / 0.1) ** 2
        rep = min(20, max(1, int(math.ceil((worst / 0.1) ** 2))))
        qr = type(q)(q.name, q.steps * rep, q.fixture, estimate=mag_model, start_attitude=q.start_attitude)
        P = D._inv(dq.info(D.structure_of(qr)))
        worst_rep = max(math.sqrt(P[i, i]) for i in idx)
        earth.append((name, q.duration / units.HOUR, worst, need, rep, qr.duration / units.HOUR, worst_rep))
    log("  Earth-field-only: done")
    return base, best_coil, best_att, earth


def figure(rows, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.4))
    for ax, k, title in ((axes[0], 1, "all sources (geomagnetic included)"),
                         (axes[1], 2, "calibrated sources only (no geomagnetic)")):
        for name, pts in rows.items():
            hs = [p[0] for p in pts if p[k] is not None]
            vs = [p[k] for p in pts if p[k] is not None]
            style = "-o" if name.startswith("designed") else "--s"
            ax.plot(hs, vs, style, label=name, ms=4)
        ax.set_xlabel("total procedure time [h]")
        ax.set_ylabel("100 h TRMS after calibration [nm]")
        ax.set_yscale("log")
        ax.set_xticks(HOURS)
        ax.grid(True, which="both", alpha=0.3)
        ax.set_title(title, fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, fontsize=8, loc="lower center", ncol=4, frameon=False)
    fig.suptitle("Mission error after calibration vs procedure time (jo2023-16 scheme, 100 h, exact covariance)",
                 fontsize=11)
    fig.tight_layout(rect=(0, 0.1, 1, 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m rins_cal.fit.design_doc", description=__doc__.split("\n")[0])
    ap.add_argument("--out", default="docs/procedure-design.md")
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--write-preset", action="store_true")
    ap.add_argument("--update-mc", action="store_true",
                    help=f"only redo the Monte Carlo section of --out from docs/figures/{MC_JSON} (written by the "
                         "slow test tests/test_design_mc.py with RINS_DESIGN_MC_OUT)")
    args = ap.parse_args(argv)
    t0 = time.perf_counter()

    def log(msg):
        print(f"[{time.perf_counter() - t0:6.0f} s] {msg}", file=sys.stderr, flush=True)

    root = Path(args.out).parent
    if args.update_mc:
        import json
        text = Path(args.out).read_text()
        mc = json.loads((root / "figures" / MC_JSON).read_text())
        a, b = text.index(MC_BEGIN), text.index(MC_END) + len(MC_END) + 1
        Path(args.out).write_text(text[:a] + render_mc(mc) + text[b:])
        log(f"wrote the Monte Carlo section of {args.out}")
        return 0
    if args.write_preset:
        from importlib.resources import files
        path = Path(str(files("rins_cal.presets.procedures") / "multi-64.toml"))
        head = path.read_text().split("steps = [", 1)[0]
        body = D.procedure_toml(multi64()).split("steps = [", 1)[1]
        path.write_text(head + "steps = [" + body)
        log(f"wrote {path}")
    hours = (2, 12) if args.quick else HOURS
    log("trade-off curves")
    rows, designs = tradeoff(hours, args.quick, log)
    fig = root / "figures" / "procedure-design-tradeoff.png"
    fig.parent.mkdir(parents=True, exist_ok=True)
    figure(rows, fig)
    log("after alignment")
    align = alignment_table(rows, log)
    log("attitude sequences")
    seqs = sequences(rows, designs)
    seq_fig = root / "figures" / "procedure-design-sequences.png"
    sequence_figure(seqs, seq_fig)
    log("separability")
    base, best_coil, best_att, earth = separability(log)
    mc = None
    mc_path = root / "figures" / MC_JSON
    if mc_path.exists():
        import json
        mc = json.loads(mc_path.read_text())
    text = render(rows, hours, base, best_coil, best_att, earth, fig.name, align=align, seqs=seqs,
                  seq_fig=seq_fig.name, mc=mc)
    Path(args.out).write_text(text)
    log(f"wrote {args.out}")
    return 0


MC_BEGIN, MC_END = "<!-- monte-carlo -->", "<!-- /monte-carlo -->"


def render_mc(mc) -> str:
    """The Monte Carlo section (between markers, so ``--update-mc`` can redo it alone)."""
    L = [MC_BEGIN]
    if not mc:
        L.append(f"\n## Monte Carlo\n\nNot run at this commit (`docs/figures/{MC_JSON}` missing).\n")
    else:
        L.append("\n## Monte Carlo: the gain is real\n")
        L.append(f"`tests/test_design_mc.py::test_designed_procedure_beats_the_shipped_one_in_monte_carlo` (slow; "
                 f"`RINS_DESIGN_MC_OUT=docs/figures/{MC_JSON} pytest -m slow ...`): the shipped `dwell-zyy-coil` "
                 f"with its stops halved ({mc['procedure_hours']:.2f} h) and the same procedure with durations and "
                 f"coil fields designed for the mission criterion, each simulated for the same {mc['runs']} IMUs "
                 f"(error draw and noise stream k for IMU k), fitted with `rins_cal.fit`, compensated, and the "
                 f"{mc['mission_hours']:g} h mission mean square of the residual computed with the engine's M "
                 f"(plus the fitted T_th's effect):\n")
        L.append("| procedure | Monte Carlo TRMS [nm] | bound [nm] | mean square [nm^2] (standard error) | "
                 "Monte Carlo - bound [standard errors] | IMUs with T_th estimated |")
        L.append("|---|---|---|---|---|---|")
        for k in ("designed", "shipped"):
            z = (mc['mean_square_nm2'][k] - mc['bound_nm'][k] ** 2) / mc['se_nm2'][k]
            L.append(f"| {k} | {mc['trms_nm'][k]:.4f} | {mc['bound_nm'][k]:.4f} | "
                     f"{mc['mean_square_nm2'][k]:.3g} ({mc['se_nm2'][k]:.2g}) | {z:+.2f} | "
                     f"{sum(mc['tau_estimated'][k])} of {mc['runs']} |")
        L.append(f"\nPaired over the IMUs, the designed procedure lowers the mean square by "
                 f"{mc['paired_gain_nm2']:.3g} nm^2 (standard error {mc['paired_gain_se_nm2']:.2g}, z = "
                 f"{mc['paired_z']:.1f}; the test asserts z > 2, one-sided); it is better on "
                 f"{100 * mc['designed_better_fraction']:.0f} % of the IMUs. The test also asserts that each "
                 f"Monte Carlo is within 15 % plus three standard errors of its bound, on either side: the fit "
                 f"achieves the design's prediction, so the bound the designer optimises is the error the lab "
                 f"will get.\n")
    L.append(MC_END)
    return "\n".join(L) + "\n"


def render(rows, hours, base, best_coil, best_att, earth, figname, align=(), seqs=None, seq_fig="", mc=None):
    from ..procedure import format_attitude
    L = []
    L.append((Path(__file__).with_name("design_doc_template.md")).read_text())
    L.append("\n## Trade-off: mission error after calibration against procedure time\n")
    L.append(f"![trade-off](figures/{figname})\n")
    L.append("100 h TRMS after calibration, nm (scheme jo2023-16, site and error table of the scenario jo2023; "
             "each procedure with its own `estimate` model; shipped procedures with their stops scaled to the "
             "total time; left: all sources, right: the calibrated sources only):\n")
    L.append("| procedure | " + " | ".join(f"{h} h" for h in hours) + " |")
    L.append("|---|" + "---|" * len(hours))
    for name, pts in rows.items():
        cells = [("-" if p[1] is None else f"{p[1]:.3f} / {p[2]:.3f}") for p in pts]
        L.append(f"| {name} | " + " | ".join(cells) + " |")
    if align:
        L.append(f"\n## After calibration and alignment\n")
        L.append(f"`--alignment {ALIGN_H:g}`: the mission starts with a {ALIGN_H:g} h static fine alignment in its "
                 "start attitude, which takes the residual east gyro error for a heading error and the residual "
                 "horizontal accelerometer errors for tilts (`rins_cal.fit.design.alignment_map`, the closed form of "
                 "`alignment.analytic.static_limits` on the budget engine's forcing), plus the noise-limited part "
                 "(ARW / (W cos L sqrt T) in heading, VRW / (g sqrt T) in tilt). 100 h TRMS, nm:\n")
        L.append(f"| procedure | hours | after calibration | after calibration and {ALIGN_H:g} h alignment |")
        L.append("|---|---|---|---|")
        for name, h, a, b in align:
            L.append(f"| {name} | {h:.2f} | {a:.3f} | {b:.3f} |")
        L.append("")
    if seqs:
        from .design import step_list
        L.append("\n## Designed attitude sequences\n")
        L.append(f"![sequences](figures/{seq_fig})\n")
        L.append("The 12 h designs with a 2 G coil on the two fixtures (mission criterion), as step lists "
                 "(`rins-cal design --sequence --hours 12 --coil-max 2 --fixture gimbal|turntable --steps`; "
                 "attitudes are the IMU x, y, z axes in E, N, U after each step):\n")
        for fixture, p in seqs.items():
            L.append(f"**{fixture}** ({p.n_stops} stops, {p.n_turns} turns, "
                     f"{value(p, MODEL_COIL):.3f} nm after calibration):\n")
            L.append("```\n" + step_list(p) + "\n```\n")
    L.append(render_mc(mc))
    L.append("\n## Separability of the vertical magnetic and thermal columns\n")
    L.append("On `jo2023-16-long` with the model `thermal:z, magnetic:full` (plus the procedure's own terms), "
             "gravity and the vertical geomagnetic component turn with the IMU z axis together (both flip sign "
             "with it), so the z-input columns of S_m and G_th are collinear but for the thermal transients. "
             "Worst sigma / magnitude of the three entries of each column, and the correlation of the two zz "
             "entries:\n")
    L.append(f"* as shipped: sigma(S_m,.z) = {base[0]:.3g}, sigma(G_th,.z) = {base[1]:.3g} magnitudes, correlation "
             f"{base[2]:+.4f};")
    s, k, c = best_coil
    L.append(f"* best single coil setting (designer's search over every stop and +-2 G along E, N, U): stop {k + 1} "
             f"with [{', '.join(f'{v / units.GAUSS:+.0f}' for v in c)}] G gives sigma(S_m,.z) = {s[0]:.3g}, "
             f"sigma(G_th,.z) = {s[1]:.3g}, correlation {s[2]:+.3f};")
    s, m, _ = best_att
    L.append(f"* best single added attitude (one 40 min stop appended, any of the 16 gimbal attitudes): "
             f"'{format_attitude(m)}' gives sigma(S_m,.z) = {s[0]:.3g}, sigma(G_th,.z) = {s[1]:.3g}, correlation "
             f"{s[2]:+.3f}.\n")
    L.append("Earth field only, model of the procedure plus `magnetic:per-axis`: worst sigma of a diagonal S_m "
             "entry, and the time to reach 10 % of its magnitude by repeating the procedure (checked by "
             "evaluating the procedure repeated up to 20 times):\n")
    L.append("| procedure | hours | worst sigma(S_m) / magnitude | hours for 10 % (1/T scaling) | repeats | "
             "hours | worst sigma after repeats |")
    L.append("|---|---|---|---|---|---|---|")
    for name, h, w, need, rep, hr, wr in earth:
        L.append(f"| {name} | {h:.2f} | {w:.3g} | {need:.0f} | {rep} | {hr:.0f} | {wr:.3g} |")
    L.append("")
    return "\n".join(L) + "\n"


if __name__ == "__main__":  # pragma: no cover
    raise SystemExit(main())
