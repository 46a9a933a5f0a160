"""Shared fixtures: the paper's scenario and its geomagnetic field (IGRF, computed once); and
the check that a session leaves the temporary folder as it found it."""
import fnmatch
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pytest

from rins_cal.scenario import load_scenario

#: what the project's code (``rins-cal-*``) and Dask (``dask-scratch-space``, ``dask-worker-space``)
#: would leave in TMPDIR; pytest's own ``pytest-of-USER`` (it keeps the last 3 sessions) is not ours
LEFTOVER_PATTERNS = ("rins-cal-*", "dask-*")
_TMP_KEY = pytest.StashKey[tuple]()


def _ours(folder) -> set[str]:
    try:
        names = os.listdir(folder)
    except OSError:
        return set()
    return {n for n in names if any(fnmatch.fnmatch(n, p) for p in LEFTOVER_PATTERNS)}


def _leftovers(folder, names, when: str) -> str:
    return (f"the test session left {len(names)} entr{'y' if len(names) == 1 else 'ies'} in {folder} ({when}): "
            f"{', '.join(sorted(names))} (a test writes in tmp_path, the code removes its scratch folders)")


def pytest_sessionstart(session):
    """Note what is in TMPDIR before collection: a test module must not make folders there
    when imported (checked at the end of collection, a window of seconds, so another process
    on the machine rarely shows up in it; the tests themselves run with a TMPDIR of their own,
    see :func:`_session_tmpdir`)."""
    folder = tempfile.gettempdir()
    session.config.stash[_TMP_KEY] = (folder, _ours(folder))


@pytest.fixture(scope="session", autouse=True)
def _session_tmpdir(tmp_path_factory):
    """TMPDIR of the session (inherited by the commands the tests start): a folder inside
    pytest's own session folder, checked at the end for what the code (``rins-cal-*``) or
    Dask (``dask-*``) left there instead of removing it. The machine's TMPDIR stays as it was,
    and what other processes do there meanwhile cannot be mistaken for a leak."""
    folder = tmp_path_factory.mktemp("TMPDIR", numbered=False)
    old_env, old_tempdir = os.environ.get("TMPDIR"), tempfile.tempdir
    os.environ["TMPDIR"], tempfile.tempdir = str(folder), None
    try:
        yield folder
    finally:
        if old_env is None:
            os.environ.pop("TMPDIR", None)
        else:
            os.environ["TMPDIR"] = old_env
        tempfile.tempdir = old_tempdir
    left = _ours(folder)
    if left:
        pytest.fail(_leftovers(folder, left, "while the tests ran"), pytrace=False)


#: a session of at least this many tests on a cold numba cache starts ``warm_numba.py``
WARMUP_MIN_TESTS = 200
_WARMUP_KEY = pytest.StashKey[subprocess.Popen]()


def pytest_collection_finish(session):
    """On a cold numba cache (a clean clone: every kernel compiled in this one process, about
    half the suite's time on 2 cores) compile the kernels the later tests need in a second
    process (``tests/warm_numba.py``), written to the cache the tests then read. Only for a
    large session; ``RINS_CAL_TEST_WARMUP=0`` turns it off."""
    folder, before = session.config.stash[_TMP_KEY]
    made = _ours(folder) - before
    session.config.stash[_TMP_KEY] = (folder, before, _leftovers(folder, made, "when the test modules were imported")
                                      if made else None)
    root = Path(__file__).resolve().parents[1]
    cold = not list((root / "rins_cal" / "__pycache__").glob("kinematics.cheb_kernel-*.nbi"))
    if (not cold or len(session.items) < WARMUP_MIN_TESTS or os.environ.get("RINS_CAL_TEST_WARMUP", "1") == "0"
            or session.config.option.collectonly):
        return
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [str(root), os.environ.get("PYTHONPATH")])))
    session.config.stash[_WARMUP_KEY] = subprocess.Popen(
        [sys.executable, str(root / "tests" / "warm_numba.py")], cwd=root, env=env,
        stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def pytest_sessionfinish(session, exitstatus):
    """Stop the warm-up process if it still runs; fail the session if its test modules made
    folders in TMPDIR when imported."""
    warm = session.config.stash.get(_WARMUP_KEY, None)
    if warm is not None and warm.poll() is None:
        warm.terminate()
        try:
            warm.wait(timeout=10)
        except subprocess.TimeoutExpired:
            warm.kill()
            warm.wait()
    state = session.config.stash.get(_TMP_KEY, None)
    if state is not None and len(state) == 3 and state[2]:
        tr = session.config.pluginmanager.get_plugin("terminalreporter")
        if tr is not None:
            tr.ensure_newline()
            tr.write_line(state[2], red=True, bold=True)
        if session.exitstatus == pytest.ExitCode.OK:
            session.exitstatus = pytest.ExitCode.TESTS_FAILED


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
