import math
import subprocess
import sys

import numpy as np
import pytest

from rins_cal import units
from rins_cal.config import InputError
from rins_cal.scenario import load_scenario

GOOD = """
[scenario]
duration = "2 h"
scheme = "single-axis-4"
[site]
latitude = "45 deg"
longitude = "10 deg"
[errors]
gyro_bias = "0.01 deg/h"
"""


def test_jo2023_preset_matches_paper_table4():
    sc = load_scenario("jo2023")
    e = sc.errors
    assert sc.duration == 100 * units.HOUR and sc.rate_hz == 100 and sc.runs == 50
    assert e.gyro_bias == pytest.approx(0.01 * units.DEG_PER_H)
    assert e.gyro_arw == pytest.approx(0.001 * units.DEG_PER_SQRT_H)
    assert e.accel_bias == pytest.approx(50 * units.UG)
    assert e.init_tilt == pytest.approx(0.05 * 2 * math.pi / 6400)
    assert e.thermal_tau == pytest.approx(3 * 3600)
    assert math.degrees(sc.site.lat) == pytest.approx(36.35)


def test_igrf_field_at_daejeon_matches_spec():
    b = load_scenario("jo2023").field_n() / units.NT
    assert b == pytest.approx([-4500, 30108, -40346], abs=2)
    incl = math.degrees(math.atan2(-b[2], math.hypot(b[0], b[1])))
    assert incl == pytest.approx(53.0, abs=0.1)


def test_custom_scenario(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(GOOD)
    sc = load_scenario(p)
    assert sc.scheme.name == "single-axis-4" and sc.duration == 7200
    assert sc.errors.accel_bias == 0.0


@pytest.mark.parametrize("edit, key, words", [
    (("gyro_bias = \"0.01 deg/h\"", "gyro_bias = \"0.01 deg\""), "errors.gyro_bias", "expected a rate"),
    (("gyro_bias = \"0.01 deg/h\"", "gyro_bais = \"0.01 deg/h\""), "errors.gyro_bais", "unknown key"),
    (("duration = \"2 h\"", "duration = \"0 h\""), "scenario.duration", "positive"),
    (("duration = \"2 h\"\n", ""), "scenario.duration", "missing"),
    (("latitude = \"45 deg\"", "latitude = \"95 deg\""), "site.latitude", "outside"),
    (("scheme = \"single-axis-4\"", "scheme = \"nope\""), "scenario.scheme", "no scheme"),
    (("gyro_bias = \"0.01 deg/h\"", "gyro_bias = \"-0.01 deg/h\""), "errors.gyro_bias", "negative"),
])
def test_bad_scenario_files(tmp_path, edit, key, words):
    p = tmp_path / "s.toml"
    p.write_text(GOOD.replace(*edit))
    with pytest.raises(InputError) as exc:
        load_scenario(p)
    assert exc.value.key == key, str(exc.value)
    assert words in str(exc.value)


def test_cli_bad_input_exits_2_without_traceback(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text(GOOD.replace("0.01 deg/h", "0.01 furlong"))
    r = subprocess.run([sys.executable, "-m", "rins_cal.cli", "simulate", "--scenario", str(p), "-o",
                        str(tmp_path / "x.npz")], capture_output=True, text=True)
    assert r.returncode == 2
    assert "Traceback" not in r.stderr
    assert "errors.gyro_bias" in r.stderr and "fix:" in r.stderr
    assert not (tmp_path / "x.npz").exists()


def test_cli_simulate_writes_and_refuses_overwrite(tmp_path):
    out = tmp_path / "d.npz"
    args = [sys.executable, "-m", "rins_cal.cli", "simulate", "--hours", "0.02", "-o", str(out)]
    r = subprocess.run(args, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    before = out.read_bytes()
    r = subprocess.run(args + ["--seed", "9"], capture_output=True, text=True)
    assert r.returncode == 2 and "exists" in r.stderr
    assert out.read_bytes() == before


@pytest.mark.parametrize("preset", ["jo2023", "realistic-rlg"])
def test_scenario_keeps_its_name(preset):
    """The name is the file's (a loop over the quantiser keys once overwrote it with
    'accel_quantiser', which every budget and benchmark then printed as the scenario)."""
    assert load_scenario(preset).name == preset


def test_reading_a_scenario_and_the_fit_need_no_numba():
    """A fresh ``rins-cal fit`` reads a scenario; neither that nor the fit package may pull in
    numba (and through it scipy): about 0.5 s of every fresh fit (benchmarks/bench_fit.py)."""
    import subprocess
    import sys
    code = ("import sys; from rins_cal.scenario import load_scenario; load_scenario('jo2023'); "
            "import rins_cal.fit, rins_cal.fit.consistency, rins_cal.fit.select; "
            "print('numba' in sys.modules, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout.split()
    assert out == ["False", "False"]
