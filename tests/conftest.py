"""Shared fixtures: the paper's scenario and its geomagnetic field (IGRF, computed once)."""
import pytest

from rins_cal.scenario import load_scenario


@pytest.fixture(scope="session")
def scenario():
    """jo2023: Daejeon, 16-position scheme, 100 Hz, 100 h, the errors of Table 4."""
    return load_scenario("jo2023")


@pytest.fixture(scope="session")
def field(scenario):
    """The IGRF field at the site and date, ENU, tesla."""
    return scenario.field_n()


@pytest.fixture(scope="session")
def shipped_calibration(tmp_path_factory):
    """``rins-cal fit`` of the shipped calibration dataset with ``--prior jo2023`` (the
    calibration file the project writes), made once per session for the tests that read one."""
    from pathlib import Path

    from rins_cal.cli import main

    ds = Path(__file__).resolve().parents[1] / "datasets" / "cal-dwell-zyy-coil-1hz.npz"
    out = tmp_path_factory.mktemp("shipped-calibration") / "calibration.json"
    assert main(["fit", str(ds), "-o", str(out), "--prior", "jo2023"]) == 0
    return out


@pytest.fixture(scope="session")
def moored_nav_10h():
    """``(scenario, motion, result)``: 10 h at 100 Hz (3.6 M samples) on the moored preset
    ``moored-5deg-8s`` with the gimbal turning, error-free increments from the moving-base
    simulation, navigated with the vertical reference. Made once for the slow tests of
    ``test_moored.py`` and ``test_moored_strapdown.py``; the data are dropped, the result
    (one row a second) is kept."""
    from rins_cal.moored import load_motion
    from rins_cal.moving_truth import simulate_moving
    from rins_cal.navigate import navigate
    from rins_cal.sensors import SensorErrors

    sc = load_scenario("jo2023").with_(rate_hz=100.0)
    mot = load_motion("moored-5deg-8s")
    d = simulate_moving(sc, mot, SensorErrors(), duration=36000.0)
    result = navigate(d, vertical="reference")
    del d
    return sc, mot, result
