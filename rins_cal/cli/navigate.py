"""``rins-cal navigate DATASET``: free-inertial strapdown navigation over a dataset.

Prints the TRMS of the horizontal position error (NM) and the final errors; writes the
position error history as CSV (``-o``) and a plot (``--plot FILE.png``, with an SVG
beside it). Outputs are never replaced unless ``--force``.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from .. import units
from ..config import InputError
from .common import Progress, check_output

if TYPE_CHECKING:
    from ..navigate import NavResult

__all__ = ["add_parser", "run", "write_history_csv", "plot_history"]

#: CSV columns, units in the names
CSV_COLUMNS = ("time [s]", "north [m]", "east [m]", "v_E [m/s]", "v_N [m/s]", "phi_E [rad]", "phi_N [rad]",
               "phi_U [rad]")


def add_parser(sub) -> argparse.ArgumentParser:
    p = sub.add_parser("navigate", help="strapdown navigation over a dataset: position error and TRMS",
                       description="Free-inertial strapdown navigation (coning and sculling corrected, vertical "
                                   "channel held) over a dataset from 'rins-cal simulate', starting from the true "
                                   "state with the dataset's initial attitude error. Prints the TRMS of the "
                                   "horizontal position error and the final errors.")
    p.add_argument("dataset", help="dataset file (.npz) written by rins-cal simulate")
    p.add_argument("-o", "--output", help="write the error history to this CSV file")
    p.add_argument("--step", type=float,
                   help="output interval of the history, s (a multiple of two samples; default 1 s, or 2 s "
                        "where 1 s is an odd number of samples)")
    p.add_argument("--plot", help="plot north/east error vs time to this PNG file (an SVG is written beside it)")
    p.add_argument("--init", metavar="STATE.json",
                   help="start from an aligned state written by 'rins-cal align -o' (its attitude, velocity and "
                        "time) instead of the truth with the dataset's initial attitude error")
    p.add_argument("--vertical", choices=("held", "reference"), default="held",
                   help="vertical channel on a moving base: held at the site height (default) or the true heave "
                        "track of the dataset's motion (a perfect heave reference)")
    p.add_argument("--force", action="store_true", help="replace existing output files")
    return p


def run(args) -> int:
    from ..dataset import check_ahead, read_dataset

    outputs = []
    if args.output:
        outputs.append(Path(args.output))
    if args.plot:
        png = Path(args.plot)
        if png.suffix.lower() != ".png":
            raise InputError(f"--plot wants a .png file name, got {args.plot!r}", key="--plot",
                             fix="e.g. --plot error.png (error.svg is written beside it)")
        outputs += [png, png.with_suffix(".svg")]
    for out in outputs:
        check_output(out, args.force)
    if args.step is not None and not (args.step > 0 and np.isfinite(args.step)):
        raise InputError(f"--step must be a positive number of seconds, got {args.step}", key="--step")
    init = None
    if args.init:
        from alignment.state import read_aligned_state
        init = read_aligned_state(args.init).to_nav_state()
    data = read_dataset(args.dataset, members=("q_ns",), mmap=True)   # streamed: only dtheta, dv read in full
    check_ahead(data)            # their CRC and finiteness checked on a thread from now, while numba loads
    from ..navigate import navigate
    try:
        res = navigate(data, init, output_step=args.step, progress=Progress("navigate"), vertical=args.vertical)
    except ValueError as exc:
        raise InputError(str(exc), source=args.dataset, key="--step" if "output step" in str(exc) else None,
                         fix="see rins-cal navigate --help") from None
    wrote = []  # files first, then the report: a closed stdout (| head) must not lose them
    if args.output:
        write_history_csv(res, args.output, overwrite=args.force)
        wrote.append(f"wrote {args.output}: {len(res.time)} rows, every {res.output_step:g} s")
    if args.plot:
        png = Path(args.plot)
        plot_history(res, png, title=Path(args.dataset).name)
        wrote.append(f"wrote {png} and {png.with_suffix('.svg')}")
    print(summary(res, args.dataset))
    for line in wrote:
        print(line)
    return 0


def summary(res: "NavResult", name: str = "") -> str:
    pe = res.final_pos_err
    phi = res.final_att_err
    lines = [
        f"navigate {name}: {res.duration / units.HOUR:g} h at {res.rate_hz:g} Hz ({res.algorithm})",
        f"  TRMS horizontal position error: {res.trms_nm:.6g} NM ({res.trms:.6g} m)",
        f"  final position error: north {pe[0]:.6g} m, east {pe[1]:.6g} m "
        f"(radial {np.hypot(pe[0], pe[1]) / units.NM:.6g} NM)",
        f"  final velocity error: north {res.final.vel_n[1]:.6g} m/s, east {res.final.vel_n[0]:.6g} m/s",
    ]
    if np.all(np.isfinite(phi)):
        lines.append(f"  final attitude error phi (E, N, U): {phi[0] / units.ARCSEC:.6g}, {phi[1] / units.ARCSEC:.6g}, "
                     f"{phi[2] / units.ARCSEC:.6g} arcsec")
    return "\n".join(lines)


def _atomic_write(path: Path, write) -> None:
    tmp = path.with_name(f".{path.name}.part{os.getpid()}")
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def write_history_csv(res: "NavResult", path, *, overwrite: bool = False) -> Path:
    """The error history as CSV (one header row naming the units), via a temporary file."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise InputError("output file exists", source=path, fix="choose another name, or pass --force")
    table = np.column_stack([res.time, res.pos_err, res.vel_n[:, :2], res.att_err])

    def write(tmp):
        with open(tmp, "w", encoding="utf-8") as fh:
            np.savetxt(fh, table, delimiter=",", header=",".join(CSV_COLUMNS), comments="", fmt="%.12g")

    _atomic_write(path, write)
    return path


def plot_history(res: "NavResult", png, *, title: str = "") -> None:
    """North and east position error against time (h), PNG and SVG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    png = Path(png)
    fig, ax = plt.subplots(figsize=(8, 4.8), layout="constrained")
    th = res.time / units.HOUR
    ax.plot(th, res.north, label="north", lw=1.0)
    ax.plot(th, res.east, label="east", lw=1.0)
    ax.set_xlabel("time [h]")
    ax.set_ylabel("position error [m]")
    ax.set_title(f"{title}  TRMS {res.trms_nm:.4g} NM".strip())
    ax.grid(True, alpha=0.3)
    fig.legend(*ax.get_legend_handles_labels(), loc="outside lower center", ncol=2, frameon=False)
    for out in (png, png.with_suffix(".svg")):
        _atomic_write(out, lambda tmp, fmt=out.suffix[1:]: fig.savefig(tmp, format=fmt, dpi=120))
    plt.close(fig)
