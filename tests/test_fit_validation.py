"""Statistical validation of the calibration: consistency, efficiency, accuracy."""
import numpy as np
import pytest

from rins_cal import units
from rins_cal.fit.validate import accuracy, consistency, efficiency


def _check_consistency(c, nees_tol, exceed_max):
    for block, (nees, dim) in c.nees.items():
        assert abs(nees / dim - 1.0) < nees_tol, (block, nees, dim)
    assert max(c.exceed.values()) <= exceed_max
    assert np.mean(list(c.exceed.values())) < 0.02


@pytest.mark.slow       # 70 s: the default suite keeps the fast consistency checks of test_fit*.py
def test_consistency_over_25_datasets():
    c = consistency("dwell-zyy-coil", 25, rate_hz=0.5, seed=11)
    # 25 runs: the mean of a chi2_k/k has a standard deviation sqrt(2/(25 k)) (0.16 for k = 3)
    _check_consistency(c, nees_tol=0.5, exceed_max=0.08)


@pytest.mark.slow
def test_consistency_over_100_datasets():
    c = consistency("dwell-zyy-coil", 100, rate_hz=0.5)
    _check_consistency(c, nees_tol=0.2, exceed_max=0.05)
    assert len(c.tau_z) >= 50 and 0.7 < np.sqrt(np.mean(np.square(c.tau_z))) < 1.3


@pytest.mark.slow
@pytest.mark.parametrize("procedure", ["jo2023-16-long", "classic-18"])
def test_consistency_other_procedures(procedure):
    c = consistency(procedure, 100, rate_hz=0.5)
    _check_consistency(c, nees_tol=0.2, exceed_max=0.05)


def _check_efficiency(rows):
    for name, s, b in rows:
        assert 0.8 < s / b < 1.2, (name, s / b)


def test_sigmas_reach_the_cramer_rao_bound_of_the_raw_samples():
    _check_efficiency(efficiency("dwell-zyy-coil", rate_hz=0.5))


@pytest.mark.slow
@pytest.mark.parametrize("procedure", ["jo2023-16-long", "classic-18", "dwell-zyy"])
def test_efficiency_other_procedures(procedure):
    _check_efficiency(efficiency(procedure, rate_hz=0.5))


def test_default_procedure_reaches_ten_percent_of_the_paper_magnitudes():
    a = accuracy("dwell-zyy-coil", 3, rate_hz=0.5, thermal="sigma")
    assert a["hours"] == pytest.approx(18.21, abs=0.01)
    assert a["bias_max_sigma"] < 0.1 * 0.01           # deg/h: 10 % of the thermal-gradient magnitude
    assert a["magnetic_mean_sigma"] < 0.1 * 0.005     # deg/h/G: 10 % of the magnetic sensitivity
    assert a["bias_rms_error"] < 3 * a["bias_mean_sigma"]


@pytest.mark.slow
def test_default_procedure_accuracy_monte_carlo():
    a = accuracy("dwell-zyy-coil", 50, rate_hz=0.5, thermal="drawn")
    assert a["bias_max_rms_error"] < 0.1 * 0.01
    assert a["magnetic_rms_error"] < 0.1 * 0.005
    e = accuracy("dwell-zyy", 50, rate_hz=0.5, thermal="drawn")     # Earth field only
    assert e["bias_max_rms_error"] < 0.1 * 0.01
    assert "magnetic_rms_error" not in e


@pytest.mark.slow
def test_consistency_on_the_realistic_instrument_over_50_datasets():
    """Issue 9: NEES / dimension of every group within [0.7, 1.4] with the Gauss-Markov and
    wobble states on the simulator's realistic sensor processes (validate.REALISTIC), a
    wobbling base and time stamps with jitter and dropped samples: the setup of
    docs/realistic-calibration.md (python -m rins_cal.fit.realistic_doc), about 10 min."""
    from rins_cal.fit.validate import realistic_consistency
    c = realistic_consistency("dwell-zyy-coil", 50, rate_hz=1.0, seed=31, timing=True, wobble=True)
    for block, (nees, dim) in c.nees.items():
        assert 0.7 <= nees / dim <= 1.4, (block, nees / dim)
