"""rins-cal import / export: the mapping file, the exact round trip, and every refusal
(exit status 2, a message naming the file / key / row and the fix, no partial output)."""
import json
import sys
from pathlib import Path

import numpy as np
import pytest

from rins_cal import units
from rins_cal.cli import main
from rins_cal.dataset import read_dataset, write_dataset
from rins_cal.simulate import ImuData

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "datasets" / "cal-dwell-zyy-coil-1hz.npz"
sys.path.insert(0, str(ROOT / "datasets"))
import make_example_log  # noqa: E402


@pytest.fixture(scope="module")
def example():
    return make_example_log.example_data()


def test_worked_example_undoes_units_axes_and_rates(example, tmp_path, capsys):
    out = tmp_path / "ex.npz"
    assert main(["import", str(ROOT / "datasets" / "example-log.csv"), "--mapping",
                 str(ROOT / "datasets" / "example-mapping.toml"), "-o", str(out)]) == 0
    d = read_dataset(out)
    assert d.n == example.n and d.rate_hz == 10.0 and d.meta["version"] == 2
    # the log holds 13 significant digits and time to 1e-10 s: the increments agree to that
    assert np.allclose(d.dtheta, example.dtheta, rtol=2e-8, atol=1e-15)
    assert np.allclose(d.dv, example.dv, rtol=2e-8, atol=1e-15)
    assert np.allclose(d.t_stamp, example.time, atol=1e-9)
    assert d.temperature[0] == pytest.approx(298.15)
    assert d.meta["source"]["time_origin"] == pytest.approx(make_example_log.EPOCH)
    assert "gyro scale" in capsys.readouterr().out


def _with_channels(example):
    rng = np.random.default_rng(5)
    n = example.n
    t = example.time + rng.uniform(-2e-3, 2e-3, n)
    meta = {k: example.meta[k] for k in ("site", "date")}
    return ImuData(example.dtheta, example.dv, None, None, None, example.rate_hz, meta, t_stamp=t,
                   encoder=rng.uniform(-np.pi, np.pi, (n, 2)), temperature=300 + rng.standard_normal(n))


@pytest.mark.parametrize("layout", ["csv", "psins"])
def test_export_import_round_trip_bit_identical(example, tmp_path, layout, capsys):
    src = write_dataset(tmp_path / "src.npz", _with_channels(example))
    log = tmp_path / f"log.{'csv' if layout == 'csv' else 'txt'}"
    assert main(["export", str(src), "-o", str(log), "--layout", layout]) == 0
    assert main(["import", str(log), "--mapping", str(log.with_suffix(".toml")), "-o", str(tmp_path / "b.npz")]) == 0
    a, b = read_dataset(src), read_dataset(tmp_path / "b.npz")
    for k in ("dtheta", "dv", "t_stamp", "encoder", "temperature"):
        assert np.array_equal(getattr(a, k), getattr(b, k)), k
    assert b.meta["site"] == a.meta["site"] and b.meta["date"] == a.meta["date"]
    if layout == "psins":   # the PSINS defaults: wm in columns 1-3 (rad), vm 4-6 (m/s), t 7 (s), % comments
        log.write_text("% wm vm t from PSINS\n" + log.read_text())
        minimal = tmp_path / "psins.toml"
        minimal.write_text('[log]\nformat = "psins"\n[site]\nlatitude = "0.6 rad"\nlongitude = "2.2 rad"\n'
                           'height = "100 m"\ndate = 2023-01-01\n')
        assert main(["import", str(log), "--mapping", str(minimal), "-o", str(tmp_path / "c.npz")]) == 0
        c = read_dataset(tmp_path / "c.npz")
        assert np.array_equal(c.dtheta, a.dtheta) and np.array_equal(c.t_stamp, a.t_stamp) and c.encoder is None
    capsys.readouterr()


def test_export_import_fit_gives_the_same_calibration(tmp_path, capsys, shipped_calibration):
    log = tmp_path / "cal.csv"
    assert main(["export", str(SHIPPED), "-o", str(log)]) == 0
    back = tmp_path / "back.npz"
    assert main(["import", str(log), "--mapping", str(log.with_suffix(".toml")), "-o", str(back)]) == 0
    out = tmp_path / "back.json"
    assert main(["fit", str(back), "-o", str(out), "--prior", "jo2023"]) == 0
    # the shipped dataset's own fit (same command, made once per session)
    a, b = json.loads(shipped_calibration.read_text()), json.loads(out.read_text())
    assert [e["value"] for e in a["estimates"]] == [e["value"] for e in b["estimates"]]
    assert a["covariance"] == b["covariance"]
    capsys.readouterr()


def test_hdf5_log(example, tmp_path, capsys):
    h5py = pytest.importorskip("h5py")
    with h5py.File(tmp_path / "log.h5", "w") as f:
        f["imu/gyro"] = example.dtheta
        for i, ax in enumerate("xyz"):
            f[f"imu/acc_{ax}"] = example.dv[:, i]
    (tmp_path / "map.toml").write_text(
        '[time]\nrate = "10 Hz"\n[gyro]\ncolumns = "imu/gyro"\nquantity = "increment"\nunit = "rad"\n'
        '[accel]\ncolumns = ["imu/acc_x", "imu/acc_y", "imu/acc_z"]\nquantity = "increment"\nunit = "m/s"\n'
        '[site]\nlatitude = "36.35 deg"\nlongitude = "127.38 deg"\nheight = "100 m"\ndate = 2023-01-01\n')
    assert main(["import", str(tmp_path / "log.h5"), "--mapping", str(tmp_path / "map.toml"),
                 "-o", str(tmp_path / "h.npz")]) == 0
    d = read_dataset(tmp_path / "h.npz")
    assert np.array_equal(d.dtheta, example.dtheta) and np.array_equal(d.dv, example.dv) and d.t_stamp is None
    (tmp_path / "map.toml").write_text((tmp_path / "map.toml").read_text().replace("imu/acc_y", "imu/accy"))
    assert main(["import", str(tmp_path / "log.h5"), "--mapping", str(tmp_path / "map.toml"),
                 "-o", str(tmp_path / "h2.npz")]) == 2
    assert "did you mean 'imu/acc_y'" in capsys.readouterr().err and not (tmp_path / "h2.npz").exists()


# ----------------------------------------------------------------------------- refusals

BASE_MAP = """axes = ["+x", "+y", "+z"]
[time]
column = "t"
rate = "10 Hz"
[gyro]
columns = ["gx", "gy", "gz"]
quantity = "increment"
unit = "rad"
[accel]
columns = ["ax", "ay", "az"]
quantity = "increment"
unit = "m/s"
[site]
latitude = "36.35 deg"
longitude = "127.38 deg"
height = "100 m"
date = 2023-01-01
"""


def _log(tmp_path, t, dth, dv, name="log.csv"):
    p = tmp_path / name
    rows = np.column_stack([t, dth, dv])
    with open(p, "w") as fh:
        fh.write("t,gx,gy,gz,ax,ay,az\n")
        for r in rows:
            fh.write(",".join(repr(float(x)) for x in r) + "\n")
    return p


@pytest.fixture()
def good(example, tmp_path):
    n = 1200
    log = _log(tmp_path, example.time[:n], example.dtheta[:n], example.dv[:n])
    mp = tmp_path / "map.toml"
    mp.write_text(BASE_MAP)
    return log, mp, example


def _refused(capsys, tmp_path, log, mp, *words, extra=()):
    out = tmp_path / "out.npz"
    assert main(["import", str(log), "--mapping", str(mp), "-o", str(out), *extra]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    for w in words:
        assert w in err, (w, err)
    assert not out.exists() and not list(tmp_path.glob(".out.npz*"))   # no partial output
    return err


def test_good_log_imports(good, tmp_path, capsys):
    log, mp, _ = good
    assert main(["import", str(log), "--mapping", str(mp), "-o", str(tmp_path / "ok.npz")]) == 0


@pytest.mark.parametrize("change, words", [
    (lambda d: (d[0], d[1] * 0, d[2]), ["every gyro value is zero"]),
    (lambda d: (d[0], d[1], d[2] * 0 + d[2][0]), ["accel values are constant"]),
    (lambda d: (d[0], d[1] / units.DEG, d[2]), ["gyro scale cannot be right", "degrees"]),
    (lambda d: (d[0], d[1] * 10.0, d[2]), ["gyro scale cannot be right", "rates", "gyro.quantity = 'rate'"]),
    (lambda d: (d[0], d[1], d[2] * 10.0), ["accel scale cannot be right", "accel.quantity = 'rate'"]),
    (lambda d: (d[0], np.where(np.arange(len(d[1]))[:, None] == 17, np.nan, d[1]), d[2]),
     ["data row 18", "'gx'", "not a finite number"]),
    (lambda d: (d[0], d[1], np.where(np.arange(len(d[2]))[:, None] == 5, np.inf, d[2])), ["data row 6", "inf"]),
    (lambda d: (np.where(np.arange(len(d[0])) == 100, d[0][98], d[0]), d[1], d[2]),
     ["not strictly increasing", "data row 101"]),
])
def test_refused_data(good, tmp_path, capsys, change, words):
    log, mp, ex = good
    n = 1200
    t, dth, dv = change((ex.time[:n].copy(), ex.dtheta[:n].copy(), ex.dv[:n].copy()))
    bad = _log(tmp_path, t, dth, dv, "bad.csv")
    _refused(capsys, tmp_path, bad, mp, *words)


@pytest.mark.parametrize("edit, words", [
    (lambda s: s.replace("[gyro]", "[gyro]\nunits = 'rad'"), ["unknown key 'gyro.units'", "did you mean 'unit'"]),
    (lambda s: s.replace("[time]", "[tiem]\n[time]"), ["unknown key 'tiem'", "did you mean 'time'"]),
    (lambda s: s.replace('unit = "rad"', 'unit = "m/s"'), ["gyro.unit", "not a unit of angle"]),
    (lambda s: s.replace('unit = "rad"', 'unit = "degs"'), ["'degs'", "did you mean 'deg'"]),
    (lambda s: s.replace('unit = "m/s"', 'unit = "g"'), ["accel.unit", "not a unit of velocity"]),
    (lambda s: s.replace('"gz"', '"g_z"'), ["column 'g_z' is not in the log", "did you mean 'gz'"]),
    (lambda s: s.replace('column = "t"', "column = 9"), ["column 9 is not in the log", "7 columns"]),
    (lambda s: s.replace('rate = "10 Hz"', 'rate = "100 Hz"'), ["time stamps say 10 Hz"]),
    (lambda s: s.replace('rate = "10 Hz"', 'rate = "10 s"'), ["time.rate", "frequency"]),
    (lambda s: s.replace('quantity = "increment"', 'quantity = "increments"', 1), ["did you mean 'increment'"]),
    (lambda s: s.replace('axes = ["+x", "+y", "+z"]', 'axes = ["+x", "+x", "+z"]'), ["log axis twice"]),
    (lambda s: s.split("[site]")[0], ["[site] table is missing"]),
    (lambda s: s.replace('height = "100 m"\n', ""), ["site.height", "required key is missing"]),
    (lambda s: s.replace('[time]\ncolumn = "t"\nrate = "10 Hz"', "[time]"), ["neither a time column nor a rate"]),
    (lambda s: 'procedure = "dwell-zyy-coil"\n' + s, ["procedure", "the log is 120 s long"]),
    (lambda s: s + "[encoder]\ncolumns = [\"e1\", \"e2\"]\n", ["column 'e1' is not in the log"]),
    (lambda s: s + "[temperature]\ncolumn = \"gx\"\nunit = \"F\"\n", ["temperature unit 'F'"]),
    (lambda s: s + "= broken", ["not valid TOML"]),
])
def test_refused_mapping(good, tmp_path, capsys, edit, words):
    log, mp, _ = good
    mp.write_text(edit(BASE_MAP))
    _refused(capsys, tmp_path, log, mp, *words)


def test_refused_paths(good, tmp_path, capsys):
    log, mp, _ = good
    _refused(capsys, tmp_path, tmp_path, mp, "is a directory")
    _refused(capsys, tmp_path, log, tmp_path, "is a directory")
    _refused(capsys, tmp_path, tmp_path / "none.csv", mp, "log file not found")
    (tmp_path / "out.npz").write_text("mine")
    assert main(["import", str(log), "--mapping", str(mp), "-o", str(tmp_path / "out.npz")]) == 2
    assert "exists" in capsys.readouterr().err and (tmp_path / "out.npz").read_text() == "mine"
    (tmp_path / "ragged.csv").write_text("t,gx,gy,gz,ax,ay,az\n1,2,3\n1,2,3,4,5,6,7,8,9\n")
    (tmp_path / "out.npz").unlink()
    _refused(capsys, tmp_path, tmp_path / "ragged.csv", mp, "cannot be parsed")
    (tmp_path / "text.csv").write_text("t,gx,gy,gz,ax,ay,az\n0.1,a,b,c,d,e,f\n0.2,1,2,3,4,5,6\n")
    _refused(capsys, tmp_path, tmp_path / "text.csv", mp, "not numbers")


def test_specific_force_in_g_taken_for_si(good, tmp_path, capsys):
    log, mp, ex = good
    bad = _log(tmp_path, ex.time[:1200], ex.dtheta[:1200], ex.dv[:1200] / ex.dt / units.G0, "g.csv")
    mp.write_text(BASE_MAP.replace('quantity = "increment"\nunit = "m/s"', 'quantity = "rate"\nunit = "m/s^2"'))
    _refused(capsys, tmp_path, bad, mp, "accel scale cannot be right", "look like g")


def test_scale_check_can_be_skipped(good, tmp_path, capsys):
    log, mp, ex = good
    bad = _log(tmp_path, ex.time[:1200], ex.dtheta[:1200] * 3e3, ex.dv[:1200], "moving.csv")
    _refused(capsys, tmp_path, bad, mp, "gyro scale")
    assert main(["import", str(bad), "--mapping", str(mp), "-o", str(tmp_path / "m.npz"), "--no-scale-check"]) == 0
