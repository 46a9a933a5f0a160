"""The calibration file (JSON, versioned) and the :class:`Calibration` it loads into.

See ``docs/calibration.md`` for the format. Values are SI inside the file (each estimate
also carries its value in a display unit). The file holds enough to

* compensate IMU data (:func:`rins_cal.fit.compensate`): the 45-vector ``theta`` of the
  calibrated terms and T_th;
* propagate the calibration into an error budget: :meth:`Calibration.residual_covariance`
  gives the covariance of the compensated residual ``theta - theta_hat`` in the 45-parameter
  layout of :data:`rins_cal.sensors.PARAM_BLOCKS`.
"""
from __future__ import annotations

import datetime as _dt
import hashlib
import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from .. import __version__, units
from ..config import InputError
from ..procedure import format_attitude
from ..sensors import N_PARAMS, PARAM_BLOCKS, SensorErrors, from_vector
from .estimate import FitResult, describe

__all__ = ["FORMAT", "VERSION", "Calibration", "load_calibration", "write_calibration", "calibration_from_fit",
           "display_unit"]

FORMAT = "rins-cal calibration"
VERSION = 1

_UNITS = {"gyro_bias": ("deg/h", units.DEG_PER_H), "accel_bias": ("ug", units.UG),
          "gyro_scale": ("ppm", units.PPM), "accel_scale": ("ppm", units.PPM),
          "gyro_misalign": ("arcsec", units.ARCSEC), "accel_misalign": ("arcsec", units.ARCSEC),
          "thermal": ("deg/h/g", units.DEG_PER_H_PER_G), "magnetic": ("deg/h/G", units.DEG_PER_H_PER_GAUSS)}


def display_unit(name: str) -> tuple[str, float]:
    """(unit name, SI factor) used to show a coordinate."""
    return _UNITS[name.split(".")[0].split("~")[0]]


@dataclass
class Calibration:
    """A loaded calibration: what compensation and the budget need, plus the record."""

    names: list
    estimate: np.ndarray          # (p,) SI
    cov: np.ndarray               # (p, p)
    E: np.ndarray                 # (45, p)
    N: np.ndarray                 # (45, q)
    nuisance_prior: np.ndarray    # (q, q)
    joint_cov: np.ndarray         # (p + q + 3 + t)^2, order [estimated, nuisance, base delta, log T_th]
    tau: float
    tau_sigma: float
    tau_estimated: bool
    mat_nb: np.ndarray
    attitude_bias: list
    record: dict = field(default_factory=dict)

    @property
    def p(self) -> int:
        return len(self.names)

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.cov))

    @property
    def theta(self) -> np.ndarray:
        """The 45-vector applied by compensation (calibrated terms; the rest zero)."""
        return self.E @ self.estimate

    def errors(self) -> SensorErrors:
        """The calibrated errors as a :class:`SensorErrors` (what compensation removes)."""
        return from_vector(self.theta, thermal_tau=self.tau)

    def estimated_blocks(self) -> list[str]:
        return [b for b, s in PARAM_BLOCKS.items() if np.any(self.E[s] != 0)]

    def residual_covariance(self, prior: np.ndarray) -> np.ndarray:
        """Covariance (45, 45) of the compensated residual ``theta - theta_hat``.

        ``prior`` (45, 45) is the covariance of ``theta`` before calibration (e.g.
        :func:`rins_cal.sensors.prior_covariance` of the budget's error table). The
        calibrated directions get the posterior of the fit; every other direction keeps
        the prior. A term the fit treated as a nuisance is not compensated, but the
        estimate of the calibrated terms is correlated with it: the residual is
        ``r = E e + N c + R rho`` with ``e = -L_c c + n`` (``L_c`` from the fit's joint
        posterior, ``n`` the noise-driven part), evaluated under ``prior``; so the result
        is positive semi-definite for any ``prior``, and equals the fit's own posterior
        when ``prior`` is the fit's prior.
        """
        prior = np.asarray(prior, dtype=float)
        if prior.shape != (N_PARAMS, N_PARAMS):
            raise ValueError(f"prior must be ({N_PARAMS}, {N_PARAMS}), got {prior.shape}")
        p, q = self.p, self.N.shape[1]
        E, N = self.E, self.N
        P = self.joint_cov
        P_aa = P[:p, :p]
        P_ac = P[:p, p:p + q]
        if q:
            L_c = -P_ac / np.diag(self.nuisance_prior)[None, :]
            noise = P_aa - L_c @ self.nuisance_prior @ L_c.T
        else:
            L_c = np.zeros((p, 0))
            noise = P_aa.copy()
        noise = _psd(noise)
        # complete [E N] to a basis of R^45 with an orthonormal R
        EN = np.hstack([E, N])
        u, s, _ = np.linalg.svd(EN, full_matrices=True)
        rank = int(np.sum(s > 1e-12 * (s[0] if s.size else 1.0)))
        R = u[:, rank:]
        T = np.hstack([E, N, R])
        Tinv = np.linalg.inv(T)
        pi = Tinv @ prior @ Tinv.T
        K = np.hstack([N - E @ L_c, R])
        pi_cr = pi[p:, p:]
        out = K @ pi_cr @ K.T + E @ noise @ E.T
        return 0.5 * (out + out.T)

    def table_rows(self, truth: SensorErrors | None = None) -> list[dict]:
        """Rows for display: name, estimate, sigma, truth and error (display units)."""
        th = None if truth is None else np.linalg.pinv(self.E) @ _theta(truth)
        rows = []
        for k, name in enumerate(self.names):
            unit, f = display_unit(name)
            row = {"name": name, "unit": unit, "estimate": self.estimate[k] / f, "sigma": self.sigma[k] / f}
            if th is not None:
                row["truth"] = th[k] / f
                row["error"] = (self.estimate[k] - th[k]) / f
            rows.append(row)
        return rows


def _theta(e: SensorErrors) -> np.ndarray:
    from ..sensors import to_vector
    return to_vector(e)


def _psd(m):
    m = 0.5 * (m + m.T)
    w, v = np.linalg.eigh(m)
    return (v * np.clip(w, 0.0, None)) @ v.T


# ----------------------------------------------------------------------------- file

def calibration_from_fit(res: FitResult, *, dataset_path=None, dataset_meta: dict | None = None,
                         prior_source: str = "", sha256: str | None = None) -> dict:
    """The JSON document of a fit."""
    meta = dataset_meta or {}
    p = res.p
    sig = res.sigma
    corr = res.est_cov / np.outer(sig, sig) if p else np.zeros((0, 0))
    truth = None
    if "truth" in meta and "errors" in meta["truth"]:
        truth = SensorErrors.from_dict(meta["truth"]["errors"])
    th_truth = None if truth is None else np.linalg.pinv(res.E) @ _theta(truth)
    est = []
    for k, name in enumerate(res.names):
        unit, f = display_unit(name)
        row = {"name": name, "description": describe(name), "value": float(res.estimate[k]),
               "sigma": float(sig[k]), "unit": unit, "value_display": float(res.estimate[k] / f),
               "sigma_display": float(sig[k] / f)}
        if th_truth is not None:
            row["truth"] = float(th_truth[k])
            row["error_over_sigma"] = float((res.estimate[k] - th_truth[k]) / sig[k]) if sig[k] > 0 else None
        est.append(row)
    joint_names = (res.names + res.nuisance_names + ["base.tilt_E", "base.tilt_N", "base.heading"]
                   + (["log_thermal_tau"] if res.tau_estimated else []))
    ab = _bias_rows(res.attitude_bias, truth)
    sab = _bias_rows(res.scheme_attitude_bias, truth)
    delta_sig = np.sqrt(np.diag(res.cov[res.p + res.q:res.p + res.q + 3, res.p + res.q:res.p + res.q + 3]))
    doc = _document(res, meta, est, corr, joint_names, ab, sab, delta_sig, dataset_path, sha256, prior_source, truth)
    return doc


def _bias_rows(rows, truth):
    ab = []
    for row in rows:
        cov = np.array(row["cov"])
        item = {"label": row["label"], "attitude": format_attitude(row["mat_bs"]), "mat_bs": row["mat_bs"],
                "u_s": row["u_s"], "bias": row["bias"], "sigma": np.sqrt(np.diag(cov)).tolist(), "cov": cov.tolist(),
                "unit": "rad/s"}
        if truth is not None:
            item["truth"] = (np.asarray(row["L"]) @ _theta(truth)).tolist()
        ab.append(item)
    return ab


def _document(res, meta, est, corr, joint_names, ab, sab, delta_sig, dataset_path, sha256, prior_source, truth):
    from .estimate import SCHEME_TABLE
    doc = {
        "format": FORMAT, "version": VERSION,
        "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        "software": f"rins-cal {__version__}",
        "model": res.spec.text, "selection": res.selection, "diagnostics": res.diagnostics,
        "units": "SI inside (rad/s, m/s^2, 1, rad, rad/s per unit gravity direction, rad/s/T, s); "
                 "*_display values in the unit named",
        "param_layout": {k: [v.start, v.stop] for k, v in PARAM_BLOCKS.items()},
        "estimates": est,
        "correlation": corr.tolist(),
        "covariance": res.est_cov.tolist(),
        "theta": res.theta.tolist(),
        "basis": {"estimated": res.E.tolist(), "nuisance": res.N.tolist(),
                  "nuisance_names": res.nuisance_names, "nuisance_prior": res.nuisance_prior.tolist(),
                  "nuisance_estimate": res.nuisance_estimate.tolist()},
        "joint": {"names": joint_names, "covariance": res.cov.tolist()},
        "thermal_tau": {"value": res.tau, "sigma": res.tau_sigma, "estimated": res.tau_estimated, "unit": "s"},
        "base": {"mat_nb": res.base_mat_nb.tolist(), "nominal_mat_nb": res.nominal_mat_nb.tolist(),
                 "delta": res.base_delta.tolist(), "sigma": delta_sig.tolist(),
                 "note": "rotation of the estimated base from the nominal, rad, about base E, N (tilt) and U "
                         "(heading)"},
        "attitude_bias": ab,
        "scheme_attitude_bias": {"scheme": SCHEME_TABLE, "rows": sab},
        "residuals": res.residuals, "noise": res.noise,
        "consistency": res.consistency, "states": res.states, "segmentation": res.segmentation,
        "bias_model": res.bias_model, "timing": res.timing,
        "fit": {"chi2": res.chi2, "n_obs": res.n_obs, "bic": res.bic},
        "prior": {"source": prior_source, "table": _table_json(res.table)},
        "procedure": meta.get("procedure"),
        "dataset": {"path": str(dataset_path) if dataset_path is not None else None, "sha256": sha256,
                    "n_samples": meta.get("n_samples"), "rate_hz": meta.get("rate_hz"),
                    "duration": meta.get("duration"), "site": meta.get("site"), "date": meta.get("date"),
                    "scenario": meta.get("scenario"), "seed": meta.get("seed"), "run": meta.get("run"),
                    "has_truth": truth is not None},
    }
    return doc


def _table_json(table) -> dict:
    d = asdict(table)
    d["fixed"] = {k: np.asarray(v).tolist() for k, v in table.fixed.items()}
    return d


def write_calibration(path, doc: dict, *, overwrite: bool = False) -> Path:
    """Write a calibration document (temporary file + rename; no overwrite unless asked)."""
    from ..outputs import atomic_write_text

    path = Path(path)
    if path.exists() and not overwrite:
        raise InputError("output file exists", source=path, fix="choose another name, or pass --force to replace it")
    return atomic_write_text(path, json.dumps(doc, indent=1, allow_nan=False) + "\n")


def load_calibration(path) -> Calibration:
    """Read a calibration file; a file of another format or version is refused."""
    path = Path(path)
    if not path.is_file():
        raise InputError("calibration file not found", source=path, fix="make one with rins-cal fit DATASET -o FILE")
    try:
        doc = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise InputError(f"not a JSON calibration file ({exc})", source=path,
                         fix="give a file written by rins-cal fit") from None
    return calibration_from_doc(doc, source=path)


def calibration_from_doc(doc: dict, source=None) -> Calibration:
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise InputError(f"not a rins-cal calibration (format {doc.get('format') if isinstance(doc, dict) else None!r})",
                         source=source, fix="give a file written by rins-cal fit")
    if doc.get("version") != VERSION:
        raise InputError(f"calibration format version {doc.get('version')!r}; this rins-cal reads version {VERSION}",
                         source=source, fix="refit the dataset with this version of rins-cal")
    try:
        names = [e["name"] for e in doc["estimates"]]
        est = np.array([e["value"] for e in doc["estimates"]], dtype=float)
        p = len(names)
        E = np.array(doc["basis"]["estimated"], dtype=float).reshape(N_PARAMS, p)
        q = len(doc["basis"]["nuisance_names"])
        N = np.array(doc["basis"]["nuisance"], dtype=float).reshape(N_PARAMS, q)
        nprior = np.array(doc["basis"]["nuisance_prior"], dtype=float).reshape(q, q)
        joint = np.array(doc["joint"]["covariance"], dtype=float)
        cov = np.array(doc["covariance"], dtype=float).reshape(p, p)
        tt = doc["thermal_tau"]
        _check_basis(E, N, source)
        return Calibration(names, est, cov, E, N, nprior, joint, float(tt["value"]), float(tt["sigma"]),
                           bool(tt["estimated"]), np.array(doc["base"]["mat_nb"], dtype=float),
                           doc.get("attitude_bias", []), doc)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"the calibration file is incomplete or damaged ({type(exc).__name__}: {exc})",
                         source=source, fix="refit the dataset") from None


def _check_basis(E: np.ndarray, N: np.ndarray, source) -> None:
    """The estimated and nuisance directions of a calibration file must be independent
    (``rins-cal fit`` writes them orthonormal): the residual covariance completes them to
    a basis of the 45 parameters, which dependent or zero columns do not allow."""
    EN = np.hstack([E, N])
    if not np.all(np.isfinite(EN)):
        raise InputError("the parameter basis contains NaN or infinite values", source=source, key="basis",
                         fix="refit the dataset")
    s = np.linalg.svd(EN, compute_uv=False) if EN.size else np.ones(1)
    if s[0] == 0 or s[-1] < 1e-8 * s[0]:
        raise InputError(f"the parameter basis is degenerate (its {EN.shape[1]} estimated and nuisance directions "
                         f"span only {int(np.sum(s > 1e-8 * s[0]))}: a column is zero or repeats another)",
                         source=source, key="basis.estimated",
                         fix="refit the dataset; rins-cal fit writes orthonormal directions")


def file_sha256(path, chunk: int = 1 << 22) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while True:
            b = fh.read(chunk)
            if not b:
                break
            h.update(b)
    return h.hexdigest()
