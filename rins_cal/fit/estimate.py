"""The calibration estimator on a GTSAM factor graph.

Graph (one per model):

* variables ``G0`` — the gyro error coordinates (estimated terms and the nuisance part of
  every other gyro term), ``A0`` — the accelerometer coordinates, ``R0`` — the base
  attitude ``nRb`` (a ``Rot3``: the stand is levelled and pointed only approximately),
  ``L0`` — ``log T_th`` when the thermal gradient is estimated. Coordinates are scaled by
  their data-sheet magnitude (or nuisance prior sigma), so the information matrix is
  well conditioned.
* per segment (a stop or a turn) one gyro and one accelerometer ``CustomFactor`` whose
  error stacks the whitened residuals of the segment's block sums (a few per stop,
  one per turn: never one factor per sample), with analytic Jacobians
  (:mod:`rins_cal.fit.model`; the Earth rate is modelled exactly, T_th enters nonlinearly);
* a linear prior factor on the nuisance coordinates (unit covariance after scaling) and a
  ``PriorFactorRot3`` on the base attitude (levelling and heading accuracy).

Initial values come from the linear problem: for a grid of T_th the model is linear in
everything else at the nominal base attitude, and a ``GaussianFactorGraph`` of
``JacobianFactor``s is solved per grid value (a profile over T_th). Then
``LevenbergMarquardtOptimizer`` polishes all variables and ``Marginals`` gives the joint
covariance.

Observability: before the nonlinear fit the information matrix of the linear problem is
formed; a requested term whose posterior sigma exceeds ``max_sigma_ratio`` times its
data-sheet magnitude (including infinitely, for a rank-deficient design) is refused with
an :class:`InputError` that names it: the procedure cannot observe it, and fitting it
would fit noise. T_th, the one nonlinear parameter, is estimated only where its linearised
sigma is below ``max_tau_sigma`` (20 % by default; beyond that its likelihood is far from
Gaussian and the linearised covariance would not describe the error): otherwise (a thermal
gradient too small to show a transient, stops too short) it is held at its prior value and
the diagnostics say so.
"""
from __future__ import annotations

import datetime as _dt
import functools
import math
from dataclasses import dataclass, field, replace

import gtsam
import numpy as np
from gtsam.symbol_shorthand import A as KA
from gtsam.symbol_shorthand import B as KB
from gtsam.symbol_shorthand import C as KC
from gtsam.symbol_shorthand import G as KG
from gtsam.symbol_shorthand import L as KL
from gtsam.symbol_shorthand import P as KP
from gtsam.symbol_shorthand import Q as KQ
from gtsam.symbol_shorthand import R as KR
from gtsam.symbol_shorthand import T as KT

from .. import earth, units
from ..config import InputError
from ..sensors import PARAM_BLOCKS, ErrorTable, prior_covariance
from .model import CalModel, SiteVectors
from .states import ProcessStates
from .stats import BlockStats, reduce_dataset
from .terms import Basis, ModelSpec, build_basis, format_model, parse_model

__all__ = ["FitOptions", "FitResult", "fit", "fit_stats", "site_vectors", "default_prior_table",
           "DEFAULT_MAGNITUDE", "describe", "bias_map"]

#: magnitude used to scale (and judge the observability of) a term whose prior is zero
DEFAULT_MAGNITUDE = {
    "gyro_bias": 0.01 * units.DEG_PER_H, "gyro_scale": 10 * units.PPM, "gyro_misalign": 10 * units.ARCSEC,
    "accel_bias": 50 * units.UG, "accel_scale": 10 * units.PPM, "accel_misalign": 10 * units.ARCSEC,
    "thermal": 0.01 * units.DEG_PER_H_PER_G, "magnetic": 0.005 * units.DEG_PER_H_PER_GAUSS,
}
_MAG_CANDIDATES = ("isotropic", "per-axis", "full")
#: the navigation scheme whose stop attitudes get a per-attitude bias table in every calibration
SCHEME_TABLE = "jo2023-16"


@dataclass
class FitOptions:
    block_time: float = 300.0                 # s, length of the blocks a stop is cut into
    max_sigma_ratio: float = 1.0 / 3.0        # refuse a term the data determine worse than this
    max_tau_sigma: float = 0.2                # estimate T_th only if sigma(log T_th) is below this (else held)
    base_tilt: float = 1.0 * units.MRAD       # 1-sigma levelling of the stand, rad
    base_heading: float = 1.0 * units.DEG     # 1-sigma heading of the stand, rad
    tau_grid_h: tuple = (0.25, 0.5, 1.0, 1.5, 2.0, 3.0, 4.5, 7.0, 10.0, 20.0)
    max_iterations: int = 100
    # time-varying errors as states of the graph (see docs/calibration.md, section 3b)
    bias_model: str = "auto"                  # "constant", "gm" (Gauss-Markov states) or "auto"
    gyro_instability: float | None = None     # GM stationary sigma, rad/s (None: the prior table's)
    gyro_correlation: float | None = None     # GM correlation time, s
    accel_instability: float | None = None    # m/s^2
    accel_correlation: float | None = None
    base_wobble: float | None = None          # GM sigma of the base rotation about E, N, U, rad
    wobble_correlation: float | None = None   # s
    robust: float = 5.0                       # Huber threshold on a block's whitened residual norm (0: off)
    strict: bool = False


@dataclass
class FitResult:
    """Estimates, covariances and diagnostics of one fit (SI units)."""

    spec: ModelSpec
    names: list                    # estimated coordinates
    estimate: np.ndarray           # (p,)
    E: np.ndarray                  # (45, p) estimated coordinates -> theta
    nuisance_names: list
    nuisance_estimate: np.ndarray  # (q,)
    N: np.ndarray                  # (45, q)
    nuisance_prior: np.ndarray     # (q, q)
    cov: np.ndarray                # (p + q + 3 + t, ...) joint: [est, nuisance, base delta, log T_th]
    tau: float                     # T_th used / estimated, s
    tau_estimated: bool
    base_mat_nb: np.ndarray        # estimated base attitude
    base_delta: np.ndarray         # (3,) rotation from the nominal, rad (E, N tilt; U heading)
    noise: dict
    residuals: dict
    attitude_bias: list
    diagnostics: list
    chi2: float
    n_obs: int
    bic: float
    table: ErrorTable
    nominal_mat_nb: np.ndarray
    selection: list = field(default_factory=list)
    scheme_attitude_bias: list = field(default_factory=list)   # in the stop attitudes of SCHEME_TABLE
    consistency: dict = field(default_factory=dict)            # see rins_cal.fit.consistency
    states: list = field(default_factory=list)                 # the time-varying states in the graph
    segmentation: list = field(default_factory=list)           # turns found in the data vs the procedure
    bias_model: dict = field(default_factory=dict)             # how the bias model was chosen (fit.select)
    timing: dict = field(default_factory=dict)                 # what the time stamps gave (fit.stats.sample_clock)

    @property
    def warnings(self) -> list:
        return list(self.consistency.get("warnings", []))

    @property
    def p(self) -> int:
        return len(self.names)

    @property
    def q(self) -> int:
        return len(self.nuisance_names)

    @property
    def est_cov(self) -> np.ndarray:
        return self.cov[:self.p, :self.p]

    @property
    def sigma(self) -> np.ndarray:
        return np.sqrt(np.diag(self.est_cov))

    @property
    def tau_sigma(self) -> float:
        if not self.tau_estimated:
            return 0.0
        return float(self.tau * math.sqrt(self.cov[-1, -1]))

    @property
    def theta(self) -> np.ndarray:
        """The 45-vector of the calibrated (estimated) terms; nuisance terms are zero."""
        return self.E @ self.estimate

    def value(self, name: str) -> tuple[float, float]:
        i = self.names.index(name)
        return float(self.estimate[i]), float(self.sigma[i])


# ----------------------------------------------------------------------------- inputs

def site_vectors(meta: dict) -> SiteVectors:
    """Earth rate, normal gravity and IGRF field at the dataset's site and date."""
    s = meta["site"]
    lat, lon, alt = float(s["lat"]), float(s["lon"]), float(s["alt"])
    date = _dt.date.fromisoformat(str(meta.get("date", "2023-01-01"))[:10])
    return SiteVectors(earth.earth_rate_n(lat), earth.gravity_n(lat, alt), _igrf(lat, lon, alt, date).copy())


@functools.lru_cache(maxsize=32)
def _igrf(lat, lon, alt, date):
    return earth.magnetic_field_n(lat, lon, alt, date)


def default_prior_table(meta: dict) -> tuple[ErrorTable, str]:
    """The data-sheet prior: the error table recorded with a simulated dataset, else the
    paper's Table 4 (scenario ``jo2023``)."""
    et = meta.get("error_table")
    if et:
        d = dict(et)
        fixed = {k: np.array(v) for k, v in d.pop("fixed", {}).items()}
        d["draw_mode"] = "normal"
        return ErrorTable(fixed=fixed, **d), "dataset error_table"
    from ..scenario import load_scenario
    return load_scenario("jo2023").errors, "scenario jo2023 (Jo & Park 2023, Table 4)"


# ----------------------------------------------------------------------------- problem

def wobble_within_blocks(st, sigma: float, tau: float, g: float, mat_nb: np.ndarray) -> np.ndarray:
    """The variance (B, 3) of the accelerometer block sums that the wobble states leave: they
    sit at the block edges and the block model sees the tilt through the mean of the two
    (the trapezoid rule), while the sum integrates the Gauss-Markov tilt between them. For a
    tilt of variance ``sigma^2`` and correlation ``tau`` over a block of ``T`` s (``u = T / tau``)
    the rule's error has the variance
    ``sigma^2 (2 tau^2 (u - 1 + e^-u) - 2 T tau (1 - e^-u) + T^2 (1 + e^-u) / 2)``
    (about ``sigma^2 T^3 / (6 tau)`` for short blocks), nearly uncorrelated with the edges;
    through gravity each of the two horizontal tilts moves the specific force by ``g`` times
    it, projected on the IMU axes in the block's attitude. 1 arcsec and 10 min over a 300 s
    stop block: 4e-3 m/s, more than the noise of a 20 ug/sqrt(Hz) accelerometer over the
    block (3.4e-3 m/s); without it the accelerometer-stop chi2 sat 30 % above its range.
    ``g``: gravity at the site (m/s^2), ``mat_nb`` the nominal base attitude."""
    T = np.asarray(st.t_hi - st.t_lo, dtype=float)
    u = T / tau
    eu = np.exp(-u)
    var_r = sigma ** 2 * (2 * tau ** 2 * (u - 1 + eu) - 2 * T * tau * (1 - eu) + T ** 2 * (1 + eu) / 2)
    var_r = np.maximum(var_r, 0.0)
    mat_sn = np.einsum("bji,kj->bik", st.segments.mat_bs0[st.seg], mat_nb)   # (B, 3, 3): mat_sb @ mat_bn
    horiz = mat_sn[:, :, 0] ** 2 + mat_sn[:, :, 1] ** 2                      # (B, 3) share of E and N
    return g ** 2 * var_r[:, None] * horiz


class _Problem:
    """One model on one dataset: scaled coordinates, residuals, graphs."""

    def __init__(self, model: CalModel, spec: ModelSpec, table: ErrorTable, options: FitOptions,
                 nominal_mat_nb: np.ndarray):
        self.model = model
        self.spec = spec
        self.table = table
        self.opt = options
        prior = _nonsingular_prior(table)
        self.gb = build_basis(spec, table, "gyro", prior_cov=prior)
        self.ab = build_basis(spec, table, "accel", prior_cov=prior)
        self.sg = np.concatenate([self._ref(self.gb), np.sqrt(np.diag(self.gb.nui_cov))])
        self.sa = np.concatenate([self._ref(self.ab), np.sqrt(np.diag(self.ab.nui_cov))])
        self.Mg = self.gb.matrix * self.sg
        self.Ma = self.ab.matrix * self.sa
        self.nominal = np.asarray(nominal_mat_nb, dtype=float)
        self.rot0 = gtsam.Rot3(self.nominal)
        self.log_tau0 = math.log(table.thermal_tau)
        self.thermal = spec.thermal
        st = model.stats
        var_g = st.sigma_gyro[None, :] ** 2 * st.count[:, None]
        if getattr(st, "path_extra", None) is not None:
            var_g = var_g + st.path_extra            # the encoder's noise in a turn's path
        self.wg = 1.0 / np.sqrt(var_g)
        self.states = ProcessStates.build(st, table, options)
        var_a = st.sigma_accel[None, :] ** 2 * st.count[:, None]
        if getattr(st, "path_extra_accel", None) is not None:
            var_a = var_a + st.path_extra_accel      # the turn path's angle error, seen through gravity
        if self.states.wobble:
            var_a = var_a + wobble_within_blocks(st, *self.states.wobble, float(np.linalg.norm(model.site.g_n)),
                                                 self.nominal)
        self.wa = 1.0 / np.sqrt(var_a)
        self.groups = [np.flatnonzero(st.seg == s) for s in np.unique(st.seg)]
        self._gcache = self._gjac = self._acache = self._ajac = None

    @staticmethod
    def _ref(b: Basis) -> np.ndarray:
        ref = b.ref.copy()
        for k, name in enumerate(b.names[:b.p]):
            if not ref[k] > 0:
                ref[k] = DEFAULT_MAGNITUDE[name.split(".")[0]]
        return ref

    @property
    def ng(self):
        return self.Mg.shape[1]

    @property
    def na(self):
        return self.Ma.shape[1]

    def theta(self, xg, xa):
        return self.Mg @ xg + self.Ma @ xa

    # -- residuals (whitened, model minus data, flattened block-major)
    def _gyro_all(self, xg, mat_bn, ell):
        """Whitened gyro residuals and Jacobians of every block, cached on the state."""
        key = (xg.tobytes(), mat_bn.tobytes(), ell)
        if self._gcache is not None and self._gcache[0] == key:
            return self._gcache[1]
        gkey = (mat_bn.tobytes(), ell)
        if self._gjac is None or self._gjac[0] != gkey:
            pred0, J, _, _ = self.model.gyro(np.zeros(45), mat_bn, ell)
            Jx = (J @ self.Mg) * self.wg[:, :, None]
            r0 = (pred0 - self.model.stats.sum_dtheta) * self.wg
            self._gjac = (gkey, Jx, r0)
        _, Jx, r0 = self._gjac
        th = self.Mg @ xg
        _, _, Jd, Jl = self.model.gyro(th, mat_bn, ell, jac_theta=False)
        e = r0 + Jx @ xg
        out = (e, Jx, Jd * self.wg[:, :, None], Jl * self.wg)
        self._gcache = (key, out)
        return out

    def _accel_all(self, xa, mat_bn):
        key = (xa.tobytes(), mat_bn.tobytes())
        if self._acache is not None and self._acache[0] == key:
            return self._acache[1]
        gkey = mat_bn.tobytes()
        if self._ajac is None or self._ajac[0] != gkey:
            pred0, J, _ = self.model.accel(np.zeros(45), mat_bn)
            Jx = (J @ self.Ma) * self.wa[:, :, None]
            r0 = (pred0 - self.model.stats.sum_dv) * self.wa
            self._ajac = (gkey, Jx, r0)
        _, Jx, r0 = self._ajac
        th = self.Ma @ xa
        _, _, Jd = self.model.accel(th, mat_bn, jac_theta=False)
        e = r0 + Jx @ xa
        out = (e, Jx, Jd * self.wa[:, :, None])
        self._acache = (key, out)
        return out

    def gyro_res(self, xg, mat_bn, ell, idx=None):
        e, Jx, Jd, Jl = self._gyro_all(xg, mat_bn, ell)
        if idx is not None:
            e, Jx, Jd, Jl = e[idx], Jx[idx], Jd[idx], Jl[idx]
        return e.ravel(), Jx.reshape(-1, self.ng), Jd.reshape(-1, 3), Jl.reshape(-1, 1)

    def accel_res(self, xa, mat_bn, idx=None):
        e, Jx, Jd = self._accel_all(xa, mat_bn)
        if idx is not None:
            e, Jx, Jd = e[idx], Jx[idx], Jd[idx]
        return e.ravel(), Jx.reshape(-1, self.na), Jd.reshape(-1, 3)

    def ell_of(self, values) -> float:
        return float(values.atVector(KL(0))[0]) if self.thermal else self.log_tau0

    # -- the nonlinear graph
    def graph(self) -> gtsam.NonlinearFactorGraph:
        """One gyro and one accelerometer factor per block (robust where asked), the process
        factors of the time-varying states, the priors."""
        g = gtsam.NonlinearFactorGraph()
        for i in range(self.model.n_blocks):
            g.add(self._block_factor("gyro", i))
            g.add(self._block_factor("accel", i))
        self.states.add_process_factors(g)
        qg, qa = self.gb.q, self.ab.q
        if qg:
            g.add(_linear_prior(KG(0), self.ng, self.gb.p))
        if qa:
            g.add(_linear_prior(KA(0), self.na, self.ab.p))
        sig = np.array([self.opt.base_tilt, self.opt.base_tilt, self.opt.base_heading])
        g.add(gtsam.PriorFactorRot3(KR(0), self.rot0, gtsam.noiseModel.Diagonal.Sigmas(sig)))
        return g

    def block_noise(self):
        if self.opt.robust and self.opt.robust > 0:
            return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(self.opt.robust),
                                                  gtsam.noiseModel.Unit.Create(3))
        return gtsam.noiseModel.Unit.Create(3)

    def _block_factor(self, sensor, i):
        extra = self.states.block_terms(self, sensor, i)      # [(key, (3, d) matrix)]
        idx = [i]
        if sensor == "gyro":
            keys = [KG(0), KR(0)] + ([KL(0)] if self.thermal else [])

            def base(values, H):
                xg = values.atVector(KG(0))
                mat_bn = values.atRot3(KR(0)).matrix().T
                e, Jx, Jd, Jl = self.gyro_res(xg, mat_bn, self.ell_of(values), idx)
                if H is not None:
                    H[0] = Jx
                    H[1] = Jd
                    if self.thermal:
                        H[2] = Jl
                return e
        else:
            keys = [KA(0), KR(0)]

            def base(values, H):
                xa = values.atVector(KA(0))
                mat_bn = values.atRot3(KR(0)).matrix().T
                e, Jx, Jd = self.accel_res(xa, mat_bn, idx)
                if H is not None:
                    H[0] = Jx
                    H[1] = Jd
                return e
        nb = len(keys)
        all_keys = keys + [k for k, _ in extra]

        def error(this, values, H):
            e = base(values, H)
            for j, (k, A) in enumerate(extra):
                e = e + A @ values.atVector(k)
                if H is not None:
                    H[nb + j] = A
            return e

        return gtsam.CustomFactor(self.block_noise(), all_keys, error)

    def block_errors(self, values):
        """Whitened residuals (B, 3) of every gyro and accelerometer block at ``values``,
        the time-varying states included (no robust weighting)."""
        xg, xa = values.atVector(KG(0)), values.atVector(KA(0))
        mat_bn = values.atRot3(KR(0)).matrix().T
        eg = self.gyro_res(xg, mat_bn, self.ell_of(values))[0].reshape(-1, 3)
        ea = self.accel_res(xa, mat_bn)[0].reshape(-1, 3)
        eg = eg + self.states.contribution(self, "gyro", values)
        ea = ea + self.states.contribution(self, "accel", values)
        return eg, ea

    # -- the linear problem at the nominal base attitude, for a fixed T_th
    def linear_graph(self, ell: float) -> gtsam.GaussianFactorGraph:
        gfg = gtsam.GaussianFactorGraph()
        mat_bn = self.nominal.T
        zg, za = np.zeros(self.ng), np.zeros(self.na)
        for idx in self.groups:
            e, Jx, Jd, _ = self.gyro_res(zg, mat_bn, ell, idx)
            unit = gtsam.noiseModel.Unit.Create(len(e))
            gfg.add(gtsam.JacobianFactor(KG(0), Jx, KR(0), Jd, -e, unit))
            e, Jx, Jd = self.accel_res(za, mat_bn, idx)
            gfg.add(gtsam.JacobianFactor(KA(0), Jx, KR(0), Jd, -e, unit))
        for key, n, p in ((KG(0), self.ng, self.gb.p), (KA(0), self.na, self.ab.p)):
            if n > p:
                sel = np.eye(n)[p:]
                gfg.add(gtsam.JacobianFactor(key, sel, np.zeros(n - p), gtsam.noiseModel.Unit.Create(n - p)))
        sig = np.array([self.opt.base_tilt, self.opt.base_tilt, self.opt.base_heading])
        gfg.add(gtsam.JacobianFactor(KR(0), np.eye(3), np.zeros(3), gtsam.noiseModel.Diagonal.Sigmas(sig)))
        return gfg

    def dense(self, xg, xa, mat_bn, ell, with_ell: bool):
        """Whitened Jacobian of the whole problem, columns [xg, xa, delta, (ell)], priors included."""
        e, Jx, Jd, Jl = self.gyro_res(xg, mat_bn, ell)
        ea, Jxa, Jda = self.accel_res(xa, mat_bn)
        ncol = self.ng + self.na + 3 + (1 if with_ell else 0)
        rows = []
        top = np.zeros((len(e), ncol))
        top[:, :self.ng] = Jx
        top[:, self.ng + self.na:self.ng + self.na + 3] = Jd
        if with_ell:
            top[:, -1] = Jl[:, 0]
        rows.append(top)
        mid = np.zeros((len(ea), ncol))
        mid[:, self.ng:self.ng + self.na] = Jxa
        mid[:, self.ng + self.na:self.ng + self.na + 3] = Jda
        rows.append(mid)
        pri = np.zeros((self.gb.q + self.ab.q + 3, ncol))
        k = 0
        for off, n, p in ((0, self.ng, self.gb.p), (self.ng, self.na, self.ab.p)):
            for j in range(p, n):
                pri[k, off + j] = 1.0
                k += 1
        sig = np.array([self.opt.base_tilt, self.opt.base_tilt, self.opt.base_heading])
        for j in range(3):
            pri[k + j, self.ng + self.na + j] = 1.0 / sig[j]
        rows.append(pri)
        return np.vstack(rows), np.concatenate([e, ea])

    # -- solve
    def initial(self) -> tuple[gtsam.Values, float, list]:
        """Profile over T_th of the linear problem; the best grid point as initial values."""
        grid = [math.log(h * units.HOUR) for h in self.opt.tau_grid_h] if self.thermal else [self.log_tau0]
        best = None
        profile = []
        for ell in grid:
            gfg = self.linear_graph(ell)
            vv = gfg.optimize()
            cost = 2.0 * gfg.error(vv)
            profile.append((math.exp(ell), cost))
            if best is None or cost < best[0]:
                best = (cost, ell, vv)
        _, ell, vv = best
        values = gtsam.Values()
        values.insert(KG(0), vv.at(KG(0)))
        values.insert(KA(0), vv.at(KA(0)))
        values.insert(KR(0), self.rot0.retract(vv.at(KR(0))))
        if self.thermal:
            values.insert(KL(0), np.array([ell]))
        return values, ell, profile

    def information_check(self, values=None) -> list:
        """Estimated coordinates whose sigma exceeds the allowed ratio of their magnitude:
        (name, ratio). Uses the linear problem (T_th held) at ``values`` (default: the
        nominal point), scaled coordinates."""
        if values is None:
            xg, xa, mat_bn, ell = np.zeros(self.ng), np.zeros(self.na), self.nominal.T, self.log_tau0
        else:
            xg, xa = values.atVector(KG(0)), values.atVector(KA(0))
            mat_bn, ell = values.atRot3(KR(0)).matrix().T, self.ell_of(values)
        J, _ = self.dense(xg, xa, mat_bn, ell, with_ell=False)
        info = J.T @ J
        est = list(range(self.gb.p)) + list(range(self.ng, self.ng + self.ab.p))
        ridge = np.zeros(info.shape[0])
        ridge[est] = 1e-10                      # a flat prior made proper, far below any data
        cov = np.linalg.inv(info + np.diag(ridge))
        names = self.gb.names[:self.gb.p] + self.ab.names[:self.ab.p]
        out = []
        for name, k in zip(names, est):
            ratio = math.sqrt(max(cov[k, k], 0.0))
            if not ratio <= self.opt.max_sigma_ratio:
                out.append((name, ratio))
        return out

    def ell_sigma(self, values) -> float:
        """sigma of log T_th from the linearised problem at ``values``."""
        xg, xa = values.atVector(KG(0)), values.atVector(KA(0))
        mat_bn = values.atRot3(KR(0)).matrix().T
        J, _ = self.dense(xg, xa, mat_bn, self.ell_of(values), with_ell=True)
        info = J.T @ J
        try:
            c = np.linalg.inv(info)
        except np.linalg.LinAlgError:
            return float("inf")
        return math.sqrt(c[-1, -1]) if c[-1, -1] > 0 else float("inf")

    def optimize(self, values) -> gtsam.Values:
        values = gtsam.Values(values)
        self.states.insert_initial(values)
        return gauss_newton(self.graph(), values, self.opt.max_iterations, self)


    def marginal_cov(self, g, values) -> np.ndarray:
        keys = [KG(0), KA(0), KR(0)] + ([KL(0)] if self.thermal else [])
        marg = gtsam.Marginals(g, values)
        return marg.jointMarginalCovariance(gtsam.KeyVector(keys)).fullMatrix()


def _nonsingular_prior(table: ErrorTable) -> np.ndarray:
    tb = table if table.draw_mode == "normal" else ErrorTable(**{**table.__dict__, "draw_mode": "normal"})
    return prior_covariance(tb)


def _linear_prior(key, n, p):
    """Unit prior on the nuisance coordinates p..n-1 of a scaled vector variable."""
    sel = np.eye(n)[p:]

    def error(this, values, H):
        x = values.atVector(key)
        if H is not None:
            H[0] = sel
        return sel @ x

    return gtsam.CustomFactor(gtsam.noiseModel.Unit.Create(n - p), [key], error)


# ----------------------------------------------------------------------------- public

def fit(data, model: str = "default", *, prior: ErrorTable | None = None, options: FitOptions | None = None,
        source=None) -> FitResult:
    """Fit a calibration dataset (:class:`~rins_cal.simulate.ImuData` with its segment table).

    ``model`` is a model string (:mod:`rins_cal.fit.terms`), ``"default"`` (the procedure's
    ``estimate`` line) or ``"auto"``. ``prior`` is the data-sheet error table (default: the
    one recorded with the dataset, else the paper's). Raises :class:`InputError` for a
    requested term the procedure cannot observe.
    """
    from threadpoolctl import threadpool_limits
    with threadpool_limits(limits=1, user_api="blas"):    # small dense algebra: BLAS threads only cost
        return _fit(data, model, prior, options, source)


def _fit(data, model, prior, options, source) -> FitResult:
    from .sanity import check_data, check_scale
    options = options or FitOptions()
    check_data(data, source, scale=False)
    wob = (options.base_wobble, options.wobble_correlation or 600.0) if options.base_wobble else None
    stats = reduce_dataset(data, block_time=options.block_time, source=source, wobble=wob)
    check_scale(stats, source)              # the units, from the block sums: before the turns are matched
    # on a large dataset the turns are found in the gyro signal in a forked process beside the
    # graph's fit; a refused match is still the error reported first
    from ..parallel import Forked
    from .stats import FORK_SAMPLES
    turns = Forked(segmentation, data, source, fork=data.n >= FORK_SAMPLES)
    try:
        res = fit_stats(stats, model, prior=prior, options=options, source=source)
    except BaseException:
        turns.result()
        raise
    res.segmentation = turns.result()
    return res


def segmentation(data, source=None) -> list:
    """Turns found in the gyro signal, matched to the dataset's procedure (refused if they
    do not match); empty when the dataset records no procedure steps."""
    from ..procedure import Procedure
    from .segment import detect_turns, match_procedure
    proc = data.meta.get("procedure")
    if not isinstance(proc, dict) or not proc.get("steps"):
        return []
    try:
        procedure = Procedure.from_dict(proc)
    except (KeyError, TypeError, ValueError) as exc:
        raise InputError(f"the dataset's procedure cannot be read ({exc})", source=source, key="meta.procedure",
                         fix="write the procedure as rins-cal does (see docs/file-formats.md)") from None
    enc = getattr(data, "encoder", None)
    # the time stamps where the log has them; else detect_turns' nominal (k + 1) dt at the few samples it needs
    return match_procedure(detect_turns(data.dtheta, data.dt, t_end=getattr(data, "t_stamp", None), encoder=enc),
                           procedure, segments=data.meta.get("segments"), source=source)


def fit_stats(stats: BlockStats, model: str = "default", *, prior: ErrorTable | None = None,
              options: FitOptions | None = None, source=None) -> FitResult:
    options = replace(options or FitOptions())      # a copy: the bias-model choice is kept on it
    meta = stats.meta
    if prior is None:
        prior, _ = default_prior_table(meta)
    cal = CalModel(stats, site_vectors(meta))
    nominal = np.array(meta.get("base_nominal", np.eye(3)), dtype=float)
    text = model.strip()
    auto = text == "auto"
    if text == "default":
        proc = meta.get("procedure") or {}
        text = proc.get("estimate") or ""
        if not text:
            raise InputError("the dataset's procedure names no default model", source=source, key="--model",
                             fix="give --model, e.g. --model 'gyro_bias, accel_bias'")
    if auto:
        text = "gyro_bias, gyro_scale, gyro_misalign, thermal, magnetic:auto, accel_bias, accel_scale, accel_misalign"
    spec = parse_model(text)
    selection = []
    if auto:
        spec = _auto_terms(cal, spec, prior, options, nominal, selection)
    if spec.magnetic == "auto":
        res = _select_magnetic(cal, spec, prior, options, nominal, source, selection, explicit=not auto)
    else:
        res = _fit_spec(cal, spec, prior, options, nominal, source)
        res.selection = selection
    res.selection = list(res.selection) + ["bias model (auto): " + t for t in res.bias_model.get("table", [])]
    return res


def _auto_terms(cal, spec, prior, options, nominal, notes) -> ModelSpec:
    """Drop the axes/columns of each term that the procedure does not observe."""
    terms = dict(spec.terms)
    mag = terms.pop("magnetic", None)
    for _ in range(40):
        sp = ModelSpec(terms, format_model(terms))
        pb = _Problem(cal, sp, prior, options, nominal)
        bad = pb.information_check()
        if not bad:
            break
        # drop the axis (column) of the worst coordinate only: one unobservable direction can
        # make many coordinates look bad at once
        name, ratio = max(bad, key=lambda nr: nr[1] if np.isfinite(nr[1]) else np.inf)
        term, _, ent = name.partition(".")
        col = ent[-1]
        sel = terms[term].replace(col, "")
        if sel.endswith(":"):
            sel = ""
        notes.append(f"auto: {name} not observable (sigma {ratio:.2g} x its magnitude): dropped {term} axis {col}")
        if sel:
            terms[term] = sel
        else:
            terms.pop(term)
    if mag is not None:
        terms["magnetic"] = mag
    return ModelSpec(terms, format_model(terms))


def _select_magnetic(cal, spec, prior, options, nominal, source, notes, explicit) -> FitResult:
    """Choose the structure of S_m by the Bayesian information criterion. Each candidate is
    fitted as a *restricted* model (S_m exactly isotropic / diagonal / full: the prior of the
    magnetic block is given that structure, so nothing outside it is left as a nuisance);
    the chosen structure is then refitted with the data-sheet prior, so its covariance
    keeps accounting for what the structure leaves out."""
    fits = []
    refused = []
    # the candidates are restricted on purpose: the bias model is chosen on the final fit only
    # (a restricted structure's residuals would pass for bias instability)
    cand_opts = replace(options, bias_model="constant") if _auto_bias(options) else options
    for structure in _MAG_CANDIDATES:
        restricted = replace(prior, magnetic_model=structure)
        try:
            fits.append(_fit_spec(cal, spec.with_magnetic(structure), restricted, cand_opts, nominal, source))
        except InputError as exc:
            if "not observable" not in exc.message:
                raise
            refused.append((structure, exc.message))
    if not fits:
        if explicit:
            raise InputError("magnetic sensitivity is not observable by this procedure in any structure "
                             "(isotropic, per-axis, full): " + "; ".join(m for _, m in refused), source=source,
                             key="--model", fix="drop 'magnetic' from --model, or use a procedure with applied "
                                                "coil fields (e.g. dwell-zyy-coil)")
        res = _fit_spec(cal, spec.with_magnetic(None), prior, options, nominal, source)
        res.selection = notes + ["magnetic: not observable in any structure; left as a nuisance"]
        return res
    lines = [f"magnetic:{r.spec.magnetic}: BIC {r.bic:.1f} (chi2 {r.chi2:.1f}, {r.p} estimated)" for r in fits]
    lines += [f"magnetic:{s}: refused ({m.split(':')[0]})" for s, m in refused]
    for best in sorted(fits, key=lambda r: r.bic):
        try:
            final = _fit_spec(cal, best.spec, prior, options, nominal, source)
        except InputError as exc:
            if "not observable" not in exc.message:
                raise
            lines.append(f"magnetic:{best.spec.magnetic}: refused once the rest of the data-sheet prior is a nuisance")
            continue
        final.selection = notes + lines + [f"chosen by BIC: magnetic:{best.spec.magnetic}"]
        return final
    if explicit:
        raise InputError("magnetic sensitivity is not observable by this procedure in any structure once the "
                         "data-sheet prior of the rest is accounted for", source=source, key="--model",
                         fix="drop 'magnetic' from --model, or use a procedure with applied coil fields "
                             "(e.g. dwell-zyy-coil)")
    res = _fit_spec(cal, spec.with_magnetic(None), prior, options, nominal, source)
    res.selection = notes + lines + ["magnetic: not observable; left as a nuisance"]
    return res


def _auto_bias(options: FitOptions) -> bool:
    """The bias model is to be chosen from the data (``--bias-model auto`` without instabilities given)."""
    return (options.bias_model == "auto" and options.gyro_instability is None
            and options.accel_instability is None)


def _fit_spec(cal: CalModel, spec: ModelSpec, prior: ErrorTable, options: FitOptions, nominal,
              source) -> FitResult:
    """One model; with ``--bias-model auto`` the bias model is chosen from the data (once per
    :func:`fit_stats`, on the first model fitted; :mod:`rins_cal.fit.select`)."""
    if not _auto_bias(options):
        res = _fit_spec_once(cal, spec, prior, options, nominal, source)
        res.bias_model = {"mode": options.bias_model, "chosen_by": "options"}
        return res
    choice = getattr(options, "_bias_choice", None)
    res = None
    if choice is None:
        from .select import choose_bias_model
        const = replace(options, bias_model="constant")
        res, pb, values = _fit_spec_once(cal, spec, prior, const, nominal, source, keep=True)
        wob = (options.base_wobble, options.wobble_correlation or 600.0) if options.base_wobble else None
        choice = choose_bias_model(pb, values, res.consistency, wob)
        options._bias_choice = choice
    gm = {k: choice[k] for k in ("gyro", "accel") if choice[k] is not None}
    if gm:
        g, a = gm.get("gyro"), gm.get("accel")
        opts = replace(options, bias_model="gm", gyro_instability=g[0] if g else 0.0,
                       gyro_correlation=g[1] if g else None, accel_instability=a[0] if a else 0.0,
                       accel_correlation=a[1] if a else None)
        res = _fit_spec_once(cal, spec, prior, opts, nominal, source)
    elif res is None:
        res = _fit_spec_once(cal, spec, prior, replace(options, bias_model="constant"), nominal, source)
    res.bias_model = {"mode": "auto", "chosen_by": "likelihood of the block sums (fit.select)",
                      "gyro": None if choice["gyro"] is None else {"sigma": choice["gyro"][0], "tau": choice["gyro"][1]},
                      "accel": None if choice["accel"] is None else {"sigma": choice["accel"][0],
                                                                     "tau": choice["accel"][1]},
                      "table": choice["table"]}
    return res


def _fit_spec_once(cal: CalModel, spec: ModelSpec, prior: ErrorTable, options: FitOptions, nominal,
                   source, keep: bool = False):
    pb = _Problem(cal, spec, prior, options, nominal)
    bad = pb.information_check()
    if bad:
        lines = [f"{describe(n)} [{n}]: sigma would be {r:.3g} x its data-sheet magnitude" if np.isfinite(r)
                 else f"{describe(n)} [{n}]: not determined at all" for n, r in bad]
        raise InputError("requested terms are not observable by this procedure (limit: sigma below "
                         f"{options.max_sigma_ratio:g} x the magnitude):\n    " + "\n    ".join(lines),
                         source=source, key="--model",
                         fix="remove them from --model (or narrow the selector), or calibrate with a procedure that "
                             "excites them")
    values, ell0, profile = pb.initial()
    diagnostics = []
    if pb.thermal:
        s_ell = pb.ell_sigma(values)
        if not s_ell <= options.max_tau_sigma:
            diagnostics.append(f"T_th not determined by this dataset (sigma(T)/T = {s_ell:.2g} at the linear "
                               f"solution); held at its prior {prior.thermal_tau / units.HOUR:g} h")
            pb.thermal = False
            values = _without_ell(values)
    result = pb.optimize(values)
    g = pb.graph()
    cov = _marginals(pb, g, result)
    if pb.thermal:
        s_ell = math.sqrt(cov[-1, -1]) if cov is not None else float("inf")
        if not s_ell <= options.max_tau_sigma:
            diagnostics.append(f"T_th not determined by this dataset (sigma(T)/T = {s_ell:.2g}); held at its "
                               f"prior {prior.thermal_tau / units.HOUR:g} h")
            pb.thermal = False
            result = pb.optimize(_without_ell(result))
            g = pb.graph()
            cov = _marginals(pb, g, result)
    if cov is None:
        raise InputError("the fit is singular (the information matrix is not positive definite)", source=source,
                         key="--model", fix="estimate fewer terms")
    res = _package(pb, g, result, cov, diagnostics, profile)
    res.timing = dict(cal.stats.timing)
    return (res, pb, result) if keep else res


def _without_ell(values) -> gtsam.Values:
    out = gtsam.Values()
    for k in (KG(0), KA(0)):
        out.insert(k, values.atVector(k))
    out.insert(KR(0), values.atRot3(KR(0)))
    return out


def _marginals(pb, g, values):
    try:
        return pb.marginal_cov(g, values)
    except RuntimeError:
        return None


def _package(pb: _Problem, g, values, cov_scaled, diagnostics, profile) -> FitResult:
    xg, xa = values.atVector(KG(0)), values.atVector(KA(0))
    rot = values.atRot3(KR(0))
    mat_nb = rot.matrix()
    mat_bn = mat_nb.T
    ell = pb.ell_of(values)
    pgp, pap = pb.gb.p, pb.ab.p
    # coordinate order of the result: [est_g, est_a, nui_g, nui_a, delta, (ell)]
    order = (list(range(pgp)) + list(range(pb.ng, pb.ng + pap)) + list(range(pgp, pb.ng))
             + list(range(pb.ng + pap, pb.ng + pb.na)) + list(range(pb.ng + pb.na, cov_scaled.shape[0])))
    scale = np.concatenate([pb.sg, pb.sa, np.ones(cov_scaled.shape[0] - pb.ng - pb.na)])
    x = np.concatenate([xg, xa])
    cov = (cov_scaled * np.outer(scale, scale))[np.ix_(order, order)]
    xs = (x * scale[:pb.ng + pb.na])
    p = pgp + pap
    est_idx = list(range(pgp)) + list(range(pb.ng, pb.ng + pap))
    nui_idx = list(range(pgp, pb.ng)) + list(range(pb.ng + pap, pb.ng + pb.na))
    E = np.hstack([pb.gb.est, pb.ab.est])
    N = np.hstack([pb.gb.nui, pb.ab.nui])
    q = N.shape[1]
    nprior = np.zeros((q, q))
    nprior[:pb.gb.q, :pb.gb.q] = pb.gb.nui_cov
    nprior[pb.gb.q:, pb.gb.q:] = pb.ab.nui_cov
    names = pb.gb.names[:pgp] + pb.ab.names[:pap]
    nnames = pb.gb.names[pgp:] + pb.ab.names[pap:]
    # residuals
    st = pb.model.stats
    eg, ea = pb.block_errors(values)
    stop = st.is_stop
    resid = {}
    for nm, e, sel in (("gyro_stops", eg, stop), ("gyro_turns", eg, ~stop), ("accel_stops", ea, stop),
                       ("accel_turns", ea, ~stop)):
        z = e[sel]
        resid[nm] = {"n": int(z.size), "chi2": float(np.sum(z ** 2)),
                     "rms": float(np.sqrt(np.mean(z ** 2))) if z.size else 0.0,
                     "max_abs": float(np.max(np.abs(z))) if z.size else 0.0}
    chi2_data = float(np.sum(eg ** 2) + np.sum(ea ** 2))
    n_obs = int(eg.size + ea.size)
    chi2 = 2.0 * g.error(values)
    k = p + (1 if pb.thermal else 0)
    resid["total"] = {"n": n_obs, "chi2": chi2_data, "dof": n_obs - k,
                      "chi2_per_dof": chi2_data / max(1, n_obs - k)}
    bic = chi2 + k * math.log(max(2, 3 * st.n_samples))
    delta = gtsam.Rot3.Logmap(gtsam.Rot3(pb.nominal).between(rot))
    tau = math.exp(ell)
    noise = {"arw": st.arw.tolist(), "vrw": st.vrw.tolist(), "noise_dof": st.noise_dof,
             "gyro_quantisation_rms": (st.quant_gyro if st.quant_gyro is not None else np.zeros(3)).tolist(),
             "accel_quantisation_rms": (st.quant_accel if st.quant_accel is not None else np.zeros(3)).tolist(),
             "method": "differences of adjacent sums of L samples in the stops, L up to 5 min: "
                       "E[D^2] = 2 L s2 + 6 rq2 (white noise apart from quantisation)"}
    res = FitResult(pb.spec, names, xs[est_idx], E, nnames, xs[nui_idx], N, nprior, cov, tau, pb.thermal,
                    mat_nb, np.asarray(delta), noise,
                    resid, [], diagnostics, chi2, n_obs, bic, pb.table, pb.nominal)
    res.attitude_bias = attitude_bias_table(res, st.segments, mat_bn, pb.model.site)
    res.states = pb.states.describe()
    from .consistency import consistency_report
    res.consistency = consistency_report(pb, g, values, eg, ea, res)
    from ..scheme import load_scheme
    res.scheme_attitude_bias = attitude_bias_table(res, st.segments, mat_bn, pb.model.site,
                                                   load_scheme(SCHEME_TABLE).stop_attitudes())
    if profile and pb.thermal:
        res.diagnostics.append("T_th profile (h: chi2): " + ", ".join(f"{t / units.HOUR:g}: {c:.1f}"
                                                                     for t, c in profile))
    return res


def bias_map(u_s) -> np.ndarray:
    """(3, 45): theta -> the steady gyro bias b_g + G_th u_s for the gravity direction u_s."""
    L = np.zeros((3, 45))
    L[:, PARAM_BLOCKS["gyro_bias"]] = np.eye(3)
    t0 = PARAM_BLOCKS["thermal"].start
    for r in range(3):
        L[r, t0 + 3 * r:t0 + 3 * r + 3] = u_s
    return L


def attitude_bias_table(res: FitResult, segs, mat_bn, site, mats=None) -> list:
    """Steady gyro bias b_g + G_th u in each stop attitude of the procedure (or in the
    attitudes ``mats``), with covariance."""
    out = []
    down_b = mat_bn @ site.down_n
    if mats is None:
        labs = sorted(set(int(x) for x in segs.label if x >= 0))
        mats = [segs.mat_bs0[int(np.flatnonzero(segs.label == lab)[0])] for lab in labs]
    for lab, mat_bs in enumerate(mats):
        mat_bs = np.asarray(mat_bs, dtype=float)
        u = mat_bs.T @ down_b
        L = bias_map(u)
        LE = L @ res.E
        out.append({"label": chr(ord("A") + lab), "mat_bs": mat_bs.tolist(), "u_s": u.tolist(),
                    "bias": (LE @ res.estimate).tolist(), "cov": (LE @ res.est_cov @ LE.T).tolist(),
                    "L": L})
    return out


_DESC = {"gyro_bias": "gyro bias", "accel_bias": "accelerometer bias", "gyro_scale": "gyro scale factor",
         "accel_scale": "accelerometer scale factor", "gyro_misalign": "gyro misalignment",
         "accel_misalign": "accelerometer misalignment", "thermal": "thermal-gradient sensitivity",
         "magnetic": "magnetic sensitivity"}


def describe(name: str) -> str:
    """Readable name of a coordinate, e.g. ``thermal.xz`` -> 'thermal-gradient sensitivity of the
    x gyro to gravity along z'."""
    term, _, ent = name.partition(".")
    base = _DESC.get(term, term)
    if term in ("gyro_bias", "accel_bias", "gyro_scale", "accel_scale"):
        return f"{base}, {ent} axis"
    if term in ("gyro_misalign", "accel_misalign"):
        return f"{base} of the {ent[0]} sensor to input along {ent[1]}"
    if term == "thermal":
        return f"{base} of the {ent[0]} gyro to gravity along {ent[1]}"
    if term == "magnetic":
        return f"{base} (isotropic k)" if ent == "k" else f"{base} of the {ent[0]} gyro to field along {ent[1]}"
    return name


def gauss_newton(g: gtsam.NonlinearFactorGraph, values: gtsam.Values, max_iterations: int, owner=None,
                 rel_tol: float = 1e-10) -> gtsam.Values:
    """Gauss-Newton on the graph with step halving when the error grows (the problem is
    linear in everything but the base rotation and log T_th, and starts at the linear
    solution: it converges in a few steps). Written out rather than GTSAM's optimizer classes
    because their iterations were measured 10x slower than ``linearize`` + ``optimize`` with
    many Python factors (thread hand-over of the Python callbacks)."""
    err = g.error(values)
    it = 0
    for it in range(1, max_iterations + 1):
        delta = g.linearize(values).optimize()
        step = 1.0
        while True:
            if step == 1.0:
                trial = values.retract(delta)
            else:
                trial = values.retract(delta.scale(step))
            e_new = g.error(trial)
            if e_new <= err * (1 + 1e-12) or step < 1e-3:
                break
            step *= 0.5
        done = abs(err - e_new) <= rel_tol * max(err, 1e-300) or e_new > err
        if e_new <= err:
            values, err = trial, e_new
        if done:
            break
    if owner is not None:
        owner.iterations = it
    return values
