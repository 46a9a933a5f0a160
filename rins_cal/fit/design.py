"""Calibration procedure design against the navigation error it is for.

**Criterion.** The default is the mission's: the expected 100 h TRMS of the position error
after calibration, for a navigation scheme and site (``mission``)::

    E[TRMS^2] = trace(M R(P)) + n_white + extra

with ``M`` the exact sensitivity moment matrix of the budget engine
(:class:`rins_cal.linear.Sensitivity`), ``P`` the posterior covariance of the fit's
coordinates (the inverse of the design's information, :mod:`rins_cal.fit.design_info`) and
``R(P)`` the covariance of the compensated residual, exactly as
:meth:`rins_cal.fit.calibration.Calibration.residual_covariance` forms it: the estimated
terms are compensated, the nuisance terms are not (so ``R = N N^T + N P_ce E^T + E P_ec N^T
+ E P_ee E^T``, linear in ``P``). The uncertainty of the fitted T_th adds
``sigma(log T)^2 E[G^T M_l G]`` as in :mod:`rins_cal.fit.after`; ``n_white`` is the white
noise of the mission (ARW), ``extra`` any other additive mean square (e.g. the repeatability
of the instrument between calibration and mission), in m^2. Other criteria: ``A`` (mean
(sigma / magnitude)^2 of the chosen coordinates), ``D`` (log det), ``bias`` (mean variance
of the steady per-attitude biases in the scheme's attitudes). ``A``, ``bias`` and
``mission`` are all ``c0 + trace(W P)``.

**Continuous design** (:func:`optimise_durations`): stop durations (per group of stops) and
optionally the coil field of every stop, under a total time and a minimum stop, by IPOPT
on the CasADi expression of the information (exact gradient and Hessian).

**Sequence design** (:func:`design_sequence`): the attitudes (from the fixture's reachable
set) and coil settings of every stop, chosen by a greedy forward selection followed by
exchange passes (each position in turn is given the attitude / coil that lowers the
criterion most, until no single exchange helps), with equal stops; then the continuous
problem polishes durations and coil fields. Why this and not branch and bound: the
information is a sum over stops, and the criteria are convex in it, which is the setting
where greedy-plus-exchange (Fedorov's exchange algorithm of optimal experimental design)
reaches the optimum or very near it at a cost linear in the number of positions, while a
branch and bound over 24 attitudes x 7 coil settings per stop is exponential; the tests
check the search against brute-force enumeration on small cases.
"""
from __future__ import annotations

import hashlib
import json
import math
import os
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .. import units
from ..config import InputError
from ..procedure import Move, Procedure, Stop, format_attitude
from ..rotation import AXES, axis_rotation, skew
from ..scenario import load_scenario
from ..scheme import _snap, load_scheme
from ..sensors import (CATHODE_LAYOUTS, N_PARAMS, PARAM_BLOCKS, SensorErrors, prior_covariance,
                       repeatability_covariance, to_vector)
from .design_info import N_COL, SiteDesign, coordinates, segment_functions
from .estimate import DEFAULT_MAGNITUDE, SCHEME_TABLE, FitOptions, _nonsingular_prior, bias_map
from .terms import build_basis, parse_model

__all__ = ["design_truth", "Bound", "bound", "criterion", "Design", "Criterion", "optimise_durations",
           "DesignResult", "stop_groups", "with_durations", "procedure_toml", "step_list", "design_sequence",
           "reachable_attitudes", "mission_moments", "alignment_map", "alignment_noise", "CRITERIA"]

CRITERIA = ("mission", "A", "D", "bias")
_EXACT_HESSIAN_MAX = 2  # variables up to which IPOPT gets the exact Hessian (its AD build grows with them)
_RIDGE = 1e-6          # prior information of an estimated (scaled) coordinate: sigma = 1000 magnitudes


def design_truth(table) -> SensorErrors:
    """Data-sheet magnitudes as the truth of a design: thermal gradient at 1 sigma on its
    cathode entries, magnetic sensitivity 1 sigma on the diagonal, the rest zero (the
    information of a linear term does not depend on its value)."""
    g = np.zeros((3, 3))
    for i, j in enumerate(CATHODE_LAYOUTS[table.cathode]):
        g[i, j] = table.thermal
    return SensorErrors(thermal=g, thermal_tau=table.thermal_tau, magnetic=np.eye(3) * table.magnetic)


# ----------------------------------------------------------------------------- structure

@dataclass
class _Seg:
    kind: int
    R: np.ndarray | None = None          # stop: mat_sb
    F0: np.ndarray | None = None         # turn: mat_sb(t) = F0 + F1 cos + F2 sin
    F1: np.ndarray | None = None
    F2: np.ndarray | None = None
    gim: np.ndarray | None = None
    rate: float = 0.0
    h: float = 0.0


@dataclass
class Structure:
    """A procedure's segments with the stop durations and coil fields left as variables."""

    segments: list
    lam0: np.ndarray
    durations: np.ndarray     # (n_stops,)
    coils: np.ndarray         # (n_stops, 3) base frame, T
    turn_time: float

    @property
    def n_stops(self) -> int:
        return len(self.durations)


def structure_of(procedure: Procedure) -> Structure:
    segs, dur, coils = [], [], []
    turn_time = 0.0
    for s, mat in zip(procedure.steps, procedure.attitudes()):
        m0t = mat.T
        if s.kind == 0:
            segs.append(_Seg(0, R=m0t))
            dur.append(s.duration)
            coils.append(np.array(s.field_b, dtype=float))
        else:
            a = AXES[s.axis]
            r = math.copysign(s.rate, s.angle)
            aa = np.outer(a, a)
            segs.append(_Seg(1, F0=m0t @ aa, F1=m0t @ (np.eye(3) - aa), F2=m0t @ (-skew(a)), gim=m0t @ (a * r),
                             rate=r, h=s.duration))
            turn_time += s.duration
    return Structure(segs, procedure.mat_bs0.T.copy(), np.array(dur), np.array(coils).reshape(-1, 3), turn_time)


# ----------------------------------------------------------------------------- the design problem

class Design:
    """A model on a scenario's site and error table: the information of any procedure as a
    CasADi expression (:mod:`rins_cal.fit.design_info`), in the fit's scaled coordinates."""

    def __init__(self, model: str, scenario=None, *, truth: SensorErrors | None = None,
                 options: FitOptions | None = None, key: str = "--model"):
        from .estimate import site_vectors
        sc = scenario or load_scenario("jo2023")
        self.scenario = sc
        table = sc.errors
        self.table = table
        self.truth = truth or design_truth(table)
        self.options = options or FitOptions()
        self.spec = parse_model(model, key=key)
        if self.spec.magnetic == "auto":
            self.spec = self.spec.with_magnetic(table.magnetic_model if table.magnetic_model != "isotropic"
                                                else "isotropic")
        prior = _nonsingular_prior(table)
        self.gb = build_basis(self.spec, table, "gyro", prior_cov=prior)
        self.ab = build_basis(self.spec, table, "accel", prior_cov=prior)
        sg = np.concatenate([_refs(self.gb), np.sqrt(np.diag(self.gb.nui_cov))])
        sa = np.concatenate([_refs(self.ab), np.sqrt(np.diag(self.ab.nui_cov))])
        self.Mg = self.gb.matrix * sg
        self.Ma = self.ab.matrix * sa
        opt = self.options
        self.coords = coordinates(self.gb, self.ab, self.Mg, self.Ma, self.spec.thermal,
                                  [opt.base_tilt, opt.base_tilt, opt.base_heading])
        sv = site_vectors({"site": {"lat": sc.site.lat, "lon": sc.site.lon, "alt": sc.site.alt},
                           "date": sc.date.isoformat()})
        mat_bn = np.asarray(sc.mat_nb, dtype=float).T
        self.site = SiteDesign(mat_bn @ sv.w_ie_n, mat_bn @ (-sv.g_n), mat_bn @ sv.field_n, mat_bn @ sv.down_n,
                               np.asarray(self.truth.thermal, dtype=float), np.asarray(self.truth.magnetic, dtype=float),
                               1.0 / max(table.gyro_arw, 1e-10) ** 2, 1.0 / max(table.accel_vrw, 1e-6) ** 2)
        self.stop_fn, self.turn_fn = _functions(self.site)
        self.ell = math.log(self.truth.thermal_tau)
        c = self.coords
        self.prior_diag = c.prior + np.where(np.isin(np.arange(c.n), c.est), _RIDGE, 0.0)
        if c.ell is not None:
            self.prior_diag[c.ell] += _RIDGE

    # -- information
    def theta_info(self, st: Structure, durations=None, coils=None) -> np.ndarray:
        d = st.durations if durations is None else durations
        cl = st.coils if coils is None else coils
        import casadi as ca
        lam, dlam = ca.DM(st.lam0), ca.DM.zeros(3, 3)
        total = ca.DM.zeros(N_COL, N_COL)
        k = 0
        for seg in st.segments:       # (summed as CasADi matrices: one conversion at the end)
            if seg.kind == 0:
                out = self.stop_fn(seg.R, cl[k], d[k], lam, dlam, self.ell)
                k += 1
            else:
                out = self.turn_fn(seg.F0, seg.F1, seg.F2, seg.gim, seg.rate, seg.h, lam, dlam, self.ell)
            total = total + out[0]
            lam, dlam = out[1], out[2]
        return total.full()

    def info(self, st: Structure, durations=None, coils=None) -> np.ndarray:
        T = self.coords.T
        return T.T @ self.theta_info(st, durations, coils) @ T + np.diag(self.prior_diag)

    def info_mx(self, st: Structure, durations, coils):
        """The theta-frame information as a CasADi expression (SX or MX) of ``durations``
        (n_stops) and ``coils`` (a list of n_stops 3-vectors, symbols or numbers)."""
        import casadi as ca
        lam, dlam = ca.DM(st.lam0), ca.DM.zeros(3, 3)
        # works with SX or MX variables
        total = 0
        k = 0
        for seg in st.segments:
            if seg.kind == 0:
                out = self.stop_fn(ca.DM(seg.R), coils[k], durations[k], lam, dlam, self.ell)
                k += 1
            else:
                out = self.turn_fn(ca.DM(seg.F0), ca.DM(seg.F1), ca.DM(seg.F2), ca.DM(seg.gim), seg.rate, seg.h,
                                   lam, dlam, self.ell)
            total = total + out[0]
            lam, dlam = out[1], out[2]
        return total

    def to_coords_mx(self, theta_info):
        """Theta-frame information (MX) -> the fit's coordinates, priors added."""
        import casadi as ca
        T = ca.DM(self.coords.T)
        return ca.mtimes([T.T, theta_info, T]) + ca.DM(np.diag(self.prior_diag))

    def covariance(self, procedure: Procedure) -> np.ndarray:
        return _inv(self.info(structure_of(procedure)))

    # -- the per-attitude bias map of the navigation scheme (gyro coordinates)
    def bias_rows(self, scheme=SCHEME_TABLE) -> list:
        down_b = self.site.u_b
        sch = load_scheme(scheme) if isinstance(scheme, str) else scheme
        return [bias_map(mat_bs.T @ down_b) @ self.Mg for mat_bs in sch.stop_attitudes()]


_FN_CACHE: dict = {}


def _functions(site: SiteDesign):
    key = hashlib.sha256(b"".join(np.ascontiguousarray(np.asarray(v, dtype=float)).tobytes()
                                  for v in (site.w_b, site.f_b, site.be_b, site.u_b, site.G, site.S,
                                            [site.wg, site.wa]))).hexdigest()
    if key not in _FN_CACHE:
        if len(_FN_CACHE) > 8:
            _FN_CACHE.clear()
        _FN_CACHE[key] = segment_functions(site)
    return _FN_CACHE[key]


def _refs(b) -> np.ndarray:
    ref = b.ref.copy()
    for k, name in enumerate(b.names[:b.p]):
        if not ref[k] > 0:
            ref[k] = DEFAULT_MAGNITUDE[name.split(".")[0]]
    return ref


def _inv(info):
    """Inverse of an information matrix, Jacobi-scaled; directions the data and priors leave
    numerically undetermined (eigenvalues below 1e-15 of the largest) get the inverse of that floor."""
    d = 1.0 / np.sqrt(np.diag(info))
    a = d[:, None] * info * d[None, :]
    try:
        inv = np.linalg.inv(a)
        if np.all(np.isfinite(inv)):
            return d[:, None] * inv * d[None, :]
    except np.linalg.LinAlgError:
        pass
    w, v = np.linalg.eigh(0.5 * (a + a.T))
    w = np.maximum(w, 1e-15 * w.max())
    return d[:, None] * ((v / w) @ v.T) * d[None, :]


# ----------------------------------------------------------------------------- mission moments

@dataclass
class MissionMoments:
    """What the mission criterion needs from the budget engine, SI (m^2)."""

    M: np.ndarray            # (45, 45)
    M_ell: np.ndarray        # (9, 9) mean square of dH/dlog T_th over the thermal block
    white: float             # E[mean square] of the white noise (ARW, VRW) over the mission
    scheme: str
    hours: float


_MOMENTS: dict = {}


def _cached_moments(f, scheme: str, hours: float) -> MissionMoments | None:
    """The moments kept in cache file ``f``, or None when it is damaged (then they are
    computed again and the file rewritten: a cache entry is never trusted blindly)."""
    try:
        with np.load(f, allow_pickle=False) as z:
            M, M_ell, white = np.array(z["M"], float), np.array(z["M_ell"], float), float(z["white"])
    except Exception:  # noqa: BLE001 - any damage (truncated zip, bad header, missing member) means recompute
        return None
    n_th = PARAM_BLOCKS["thermal"].stop - PARAM_BLOCKS["thermal"].start
    if (M.shape != (N_PARAMS, N_PARAMS) or M_ell.shape != (n_th, n_th) or not np.all(np.isfinite(M))
            or not np.all(np.isfinite(M_ell)) or not (math.isfinite(white) and white >= 0)):
        return None
    return MissionMoments(M, M_ell, white, scheme, hours)


def mission_moments(scenario=None, scheme: str | None = None, hours: float = 100.0, progress=None) -> MissionMoments:
    """``M``, ``M_l`` and the white-noise mean square of the budget engine for the mission
    (scheme, site and error table of ``scenario``), cached in memory and on disk under
    ``$XDG_CACHE_HOME/rins-cal/design``."""
    from ..budget import _digest, _scenario_key, engine_for
    sc = scenario or load_scenario("jo2023")
    if scheme:
        sch = load_scheme(scheme)
        sc = sc.with_(scheme=sch)
    if not sc.scheme.closed:
        raise InputError(f"the mission scheme {sc.scheme.name!r} is not closed (its turns do not bring the IMU "
                         f"back to the start attitude), so the mission repeats no cycle", key="--scheme",
                         fix="give a closed scheme, e.g. jo2023-16")
    sc = sc.with_(duration=hours * units.HOUR)
    table = sc.errors
    key = _digest({"scenario": _scenario_key(sc), "arw": table.gyro_arw, "vrw": table.accel_vrw, "v": 1})
    if key in _MOMENTS:
        return _MOMENTS[key]
    from ..caches import cache_dir
    cache = cache_dir() / "design"
    f = cache / f"moments-{key[:24]}.npz"
    if f.exists():
        mm = _cached_moments(f, sc.scheme.name, hours)
        if mm is not None:
            _MOMENTS[key] = mm
            return mm
    eng = engine_for(sc)
    tau = table.thermal_tau
    if progress:
        progress(0, 3)
    sens = eng.sensitivity(tau)
    h = 0.01
    idx = np.arange(PARAM_BLOCKS["thermal"].start, PARAM_BLOCKS["thermal"].stop)
    hp = eng.sensitivity(tau * math.exp(h)).H[:, :, idx]
    if progress:
        progress(1, 3)
    hm = eng.sensitivity(tau * math.exp(-h)).H[:, :, idx]
    hl = (hp - hm) / (2 * h)
    sq = np.einsum("mki,mkj->mij", hl, hl)
    w = np.diff(sens.t)
    m_ell = np.einsum("m,mij->ij", w, 0.5 * (sq[1:] + sq[:-1])) / (sens.t[-1] - sens.t[0])
    white = eng.noise(table.gyro_arw, table.accel_vrw).mean_square if (table.gyro_arw or table.accel_vrw) else 0.0
    if progress:
        progress(3, 3)
    mm = MissionMoments(sens.M.copy(), m_ell, float(white), sc.scheme.name, hours)
    try:
        cache.mkdir(parents=True, exist_ok=True)
        tmp = f.with_suffix(".tmp.npz")
        np.savez(tmp, M=mm.M, M_ell=mm.M_ell, white=mm.white)
        os.replace(tmp, f)
    except OSError:
        pass
    _MOMENTS[key] = mm
    return mm


def alignment_map(scenario=None, scheme: str | None = None) -> np.ndarray:
    """``A`` (3, 45): the initial attitude error (phi_E, phi_N, phi_U, rad) that a static
    fine alignment in the mission's start attitude leaves per unit of each residual
    parameter. The alignment cannot tell a constant sensor error from an attitude error:
    it settles where the navigation-frame errors are balanced (:func:`alignment.analytic.static_limits`,
    SPEC: phi_E = -nab_N / g, phi_N = nab_E / g, phi_U = -eps_E / (W cos L) + tan L nab_E / g),
    with ``eps_n``, ``nab_n`` the gyro and accelerometer errors of every residual term in the
    start attitude (bias, scale factor and misalignment on the Earth rate and gravity, the
    settled thermal term, the magnetic term), taken from the budget engine's own forcing
    (:meth:`rins_cal.linear.model.ErrorModel.piece_coefficients` of a stop)."""
    from alignment.analytic import static_limits
    from ..linear.engine import periodic_timeline
    from ..linear.model import BASIS0, ErrorModel
    sc = scenario or load_scenario("jo2023")
    if scheme:
        sc = sc.with_(scheme=load_scheme(scheme))
    mat_nb = np.asarray(sc.mat_nb, dtype=float)
    model = ErrorModel(sc.site, mat_nb, sc.field_n())
    mat_ns0 = mat_nb @ periodic_timeline(sc.scheme, 1.0).mat_bs0[0]      # the engine's start attitude
    gamma, _, _ = model.piece_coefficients(mat_ns0[None], np.zeros((1, 3)), np.zeros(1), sc.errors.thermal_tau)
    forcing = np.einsum("b,bkp->kp", BASIS0, gamma[0])        # (5, 45) at the start of a settled stop
    eps_n = -forcing[0:3].T                                    # rad/s, (45, 3)
    nab_n = np.zeros((forcing.shape[1], 3))
    nab_n[:, 0:2] = forcing[3:5].T * model.v0                  # m/s^2 (E, N; the vertical is not aligned)
    A = static_limits(eps_n, nab_n, sc.site.lat, model.g).T
    A[:, PARAM_BLOCKS["init_att"]] = 0.0      # the calibration's own initial attitude is not the mission's
    return A


def alignment_noise(scenario, hours: float) -> np.ndarray:
    """Covariance (3, 3) of the attitude a static alignment of ``hours`` leaves from the
    sensor white noise alone (SPEC): tilt VRW / (g sqrt T), heading ARW / (W cos L sqrt T)."""
    from alignment.analytic import heading_noise_limit
    sc = scenario or load_scenario("jo2023")
    if not (hours > 0 and math.isfinite(hours)):
        raise InputError(f"the alignment time must be positive, got {hours!r} h", key="--alignment",
                         fix="give the fine alignment's duration in hours, e.g. --alignment 1")
    T = hours * units.HOUR
    t = sc.errors
    tilt = t.accel_vrw / (sc.site.g * math.sqrt(T))
    head = float(heading_noise_limit(t.gyro_arw, sc.site.lat, T))
    return np.diag([tilt ** 2, tilt ** 2, head ** 2])


# ----------------------------------------------------------------------------- criteria

@dataclass
class Criterion:
    """``c0 + trace(W P)`` (or log det for ``D``) of the covariance ``P`` of a design."""

    kind: str
    W: np.ndarray
    c0: float
    idx: np.ndarray            # coordinates of A / D
    label: str

    def value(self, P: np.ndarray) -> float:
        if self.kind == "D":
            c = P[np.ix_(self.idx, self.idx)]
            return float(np.linalg.slogdet(c)[1] / len(self.idx))
        return float(self.c0 + np.sum(self.W * P))

    def report(self, v: float) -> float:
        """The value in the units people read: the TRMS in nautical miles for ``mission``."""
        return math.sqrt(max(v, 0.0)) / units.NM if self.kind == "mission" else v

    @property
    def unit(self) -> str:
        return "nm (100 h TRMS)" if self.kind == "mission" else ""


def _term_index(design: Design, terms) -> np.ndarray:
    c = design.coords
    names = [c.names[i] for i in c.est]
    idx = [k for k, n in zip(c.est, names)
           if terms is None or any(n == t or n.startswith(t + ".") for t in terms)]
    if terms is not None and c.ell is not None and "thermal_tau" in terms:
        idx.append(c.ell)
    return np.array(idx, dtype=int)


def valid_terms(design: Design) -> list:
    c = design.coords
    names = [c.names[i] for i in c.est]
    blocks = sorted({n.split(".")[0] for n in names})
    return blocks + names + (["thermal_tau"] if c.ell is not None else [])


def make_criterion(design: Design, kind: str = "mission", terms=None, *, scheme: str | None = None,
                   hours: float = 100.0, extra_ms: float = 0.0, alignment_hours: float | None = None,
                   progress=None) -> Criterion:
    """The criterion ``kind`` (one of :data:`CRITERIA`) for ``design``; ``terms`` restricts
    A / D to those coordinates and ``mission`` to those error sources (their parameter
    blocks); ``extra_ms`` (m^2) is added to the mission's mean square.

    ``alignment_hours`` (mission only): the mission starts with a static fine alignment of
    that many hours in its start attitude, and the criterion is the TRMS after calibration
    *and* alignment: the residual parameters ``r`` (calibration residual plus the turn-on
    repeatability) leave the initial attitude ``A r`` (:func:`alignment_map`) plus the
    alignment's noise (:func:`alignment_noise`), so ``M`` becomes ``J^T M J`` with ``J`` the
    identity whose initial-attitude rows are ``A``, and the noise adds its ``trace(M_aa N)``.
    Without it the initial attitude is taken as exact (the calibration alone)."""
    if kind not in CRITERIA:
        raise InputError(f"criterion must be one of {', '.join(CRITERIA)}, got {kind!r}", key="--criterion")
    c = design.coords
    n = c.n
    if terms is not None:
        ok = set(valid_terms(design)) | set(PARAM_BLOCKS)
        bad = [t for t in terms if t not in ok]
        if bad:
            raise InputError(f"unknown term{'s' if len(bad) > 1 else ''} {', '.join(map(repr, bad))} for this "
                             f"procedure's model", key="--terms",
                             fix=f"valid terms: {', '.join(valid_terms(design))}")
    if kind in ("A", "D"):
        idx = _term_index(design, terms)
        if not len(idx):
            raise InputError(f"no estimated coordinate matches {', '.join(terms)}", key="--terms",
                             fix=f"valid terms: {', '.join(valid_terms(design))}")
        W = np.zeros((n, n))
        W[idx, idx] = 1.0 / len(idx)
        return Criterion(kind, W, 0.0, idx, f"{kind}-criterion of " + ("all estimated terms" if terms is None
                                                                      else ", ".join(terms)))
    if kind == "bias":
        W = np.zeros((n, n))
        rows = design.bias_rows()
        g = slice(0, c.ng)
        for LM in rows:
            W[g, g] += LM.T @ LM
        W /= len(rows) * 3 * (0.01 * units.DEG_PER_H) ** 2
        return Criterion(kind, W, 0.0, np.arange(0), "mean per-attitude bias variance, (0.01 deg/h)^2")
    mm = mission_moments(design.scenario, scheme, hours, progress=progress)
    M = mm.M.copy()
    align_ms = 0.0
    if alignment_hours is not None:
        ia = PARAM_BLOCKS["init_att"]
        align_ms = float(np.sum(M[ia, ia] * alignment_noise(design.scenario, alignment_hours)))
        J = np.eye(45)
        J[ia, :] = alignment_map(design.scenario, scheme)      # (its init_att columns are zero)
        M = J.T @ M @ J
    if terms is not None:
        # each source with its own effect and, after an alignment, the attitude it leaves
        keep = np.zeros(45, dtype=bool)
        for t in terms:
            blk = t.split(".")[0]
            if blk in PARAM_BLOCKS:
                keep[PARAM_BLOCKS[blk]] = True
        M = M * keep[:, None] * keep[None, :]
        align_ms = 0.0
    rep = repeatability_covariance(design.table)
    rep_ms = float(np.sum(M * rep))         # (M masked to the terms above)
    T45 = c.T[:45]
    Me, Mn = T45[:, c.est], T45[:, c.nui]
    W = np.zeros((n, n))
    W[np.ix_(c.est, c.est)] = Me.T @ M @ Me
    W[np.ix_(c.est, c.nui)] = Me.T @ M @ Mn
    W[np.ix_(c.nui, c.est)] = Mn.T @ M @ Me
    if c.ell is not None and (terms is None or any(t.split(".")[0] in ("thermal", "thermal_tau") for t in terms)):
        tb = PARAM_BLOCKS["thermal"]
        W[c.ell, c.ell] = float(np.sum(mm.M_ell * prior_covariance(design.table)[tb, tb]))
    c0 = (float(np.sum(Mn.T @ M @ Mn * np.eye(len(c.nui)))) + (mm.white if terms is None else 0.0) + extra_ms
          + rep_ms + align_ms)
    what = "calibration" if alignment_hours is None else f"calibration and a {alignment_hours:g} h static alignment"
    return Criterion("mission", W, c0, np.arange(0),
                     f"{hours:g} h TRMS after {what}, scheme {mm.scheme}" + ("" if terms is None else
                                                                             " (" + ", ".join(terms) + ")"))


# ----------------------------------------------------------------------------- bound (report)

@dataclass
class Bound:
    names: list                 # estimated coordinates (scaled by their magnitude), then thermal_tau
    cov: np.ndarray             # scaled covariance of those coordinates
    scheme_bias_var: np.ndarray  # (n_att, 3) variance of the per-attitude biases, (rad/s)^2
    hours: float
    full_cov: np.ndarray | None = None


def bound(procedure: Procedure, model: str, *, scenario=None, design: Design | None = None) -> Bound:
    """Cramer-Rao bound of ``model`` on ``procedure`` (the design information)."""
    dz = design or Design(model, scenario)
    P = dz.covariance(procedure)
    c = dz.coords
    est = list(c.est) + ([c.ell] if c.ell is not None else [])
    names = [c.names[i] for i in c.est] + (["thermal_tau"] if c.ell is not None else [])
    cg = P[:c.ng, :c.ng]
    var = np.array([np.diag(LM @ cg @ LM.T) for LM in dz.bias_rows()])
    return Bound(names, P[np.ix_(est, est)], var, procedure.duration / units.HOUR, P)


def criterion(b: Bound, kind: str, terms: tuple | None = None) -> float:
    """A / D / bias of a :class:`Bound` (kept for reports; the designer uses :class:`Criterion`)."""
    if kind == "bias":
        return float(np.mean(b.scheme_bias_var)) / (0.01 * units.DEG_PER_H) ** 2
    idx = [i for i, n in enumerate(b.names) if terms is None or any(n == t or n.startswith(t + ".") for t in terms)]
    if not idx:
        raise ValueError(f"no coordinate of the model matches {terms}")
    c = b.cov[np.ix_(idx, idx)]
    if kind == "A":
        return float(np.mean(np.diag(c)))
    if kind == "D":
        return float(np.linalg.slogdet(c)[1] / len(idx))
    raise ValueError(f"criterion must be A, D or bias, got {kind!r}")


def bound_from_blocks(procedure: Procedure, model: str, *, scenario=None, rate_hz: float = 0.2) -> np.ndarray:
    """Reference: the information of the fit's own block model (:class:`_Problem` on a
    noise-free simulation of the procedure), in the same coordinates as :class:`Design`.
    Independent of :mod:`rins_cal.fit.design_info`; the tests compare the two."""
    from ..procedure import simulate_procedure
    from .estimate import _Problem, site_vectors
    from .model import CalModel
    from .stats import reduce_dataset
    sc = (scenario or load_scenario("jo2023")).with_(rate_hz=rate_hz)
    table = sc.errors
    dz = Design(model, sc)
    data = simulate_procedure(sc, procedure, dz.truth, field_n=sc.field_n())
    st = reduce_dataset(data)
    st.sigma_gyro[:] = max(table.gyro_arw, 1e-10) * math.sqrt(st.dt)
    st.sigma_accel[:] = max(table.accel_vrw, 1e-6) * math.sqrt(st.dt)
    pb = _Problem(CalModel(st, site_vectors(data.meta)), dz.spec, table, dz.options, np.eye(3))
    th = to_vector(dz.truth)
    xg = np.linalg.lstsq(pb.Mg, th, rcond=None)[0]
    xa = np.linalg.lstsq(pb.Ma, th, rcond=None)[0]
    J, _ = pb.dense(xg, xa, sc.mat_nb.T, math.log(dz.truth.thermal_tau), with_ell=dz.spec.thermal)
    return J.T @ J


# ----------------------------------------------------------------------------- durations

def stop_groups(procedure: Procedure, how: str = "gravity") -> np.ndarray:
    """Group index of each stop: ``"gravity"`` (stops with the same gravity direction in the
    IMU and following each other share a duration), ``"stop"`` (each stop its own) or
    ``"all"`` (one duration)."""
    groups = []
    last, g = None, -1
    for s, m in zip(procedure.steps, procedure.attitudes()):
        if s.kind != 0:
            continue
        if how == "stop":
            g += 1
        elif how == "all":
            g = 0
        else:
            u = tuple(np.round(m.T @ np.array([0.0, 0.0, -1.0]), 6))
            if u != last:
                g += 1
                last = u
        groups.append(g)
    return np.array(groups, dtype=int)


def with_durations(procedure: Procedure, durations, coils=None) -> Procedure:
    """The procedure with stop k lasting ``durations[k]`` s (and the coil field ``coils[k]``, T)."""
    it = iter(range(procedure.n_stops))
    steps = []
    for s in procedure.steps:
        if s.kind == 0:
            k = next(it)
            fld = s.field_b if coils is None else tuple(float(round(v, 12)) for v in coils[k])
            steps.append(replace(s, duration=round(float(durations[k]), 3), field_b=fld))
        else:
            steps.append(s)
    return replace(procedure, steps=tuple(steps))


@dataclass
class DesignResult:
    procedure: Procedure
    durations: np.ndarray       # per stop, s
    coils: np.ndarray           # per stop, base frame, T
    before: float               # criterion of the given procedure
    after: float
    criterion: Criterion
    iterations: int
    seconds: float
    design: Design
    history: list = field(default_factory=list)
    #: sequence search: exchange passes run, whether ``max_seconds`` cut it short, whether a
    #: pass ended with no improving exchange
    search: dict = field(default_factory=dict)

    @property
    def bound_after(self) -> Bound:
        return bound(self.procedure, "", design=self.design)


def _check_budget(n_stops, turn_time, total, min_stop, key="--hours"):
    if not (min_stop > 0 and math.isfinite(min_stop)):
        raise InputError(f"the minimum stop must be positive, got {min_stop:g} s", key="--min-stop",
                         fix="give e.g. --min-stop 10 (minutes)")
    need = n_stops * min_stop + turn_time
    if total < need - 1e-6:
        raise InputError(f"the total time {total / units.HOUR:.3g} h is shorter than the {n_stops} minimum stops "
                         f"({min_stop / units.MINUTE:g} min each) and the turns ({turn_time / units.MINUTE:.3g} min): "
                         f"{need / units.HOUR:.3g} h", key=key,
                         fix=f"give at least {need / units.HOUR:.3g} h, a shorter --min-stop or fewer stops")


class _Iter:
    """IPOPT iteration callback: calls ``progress(iteration, objective)``."""

    def __new__(cls, nx, ng, report):
        import casadi as ca

        class _CB(ca.Callback):
            def __init__(self):
                ca.Callback.__init__(self)
                self.k = 0
                self.construct("design_progress", {})

            def get_n_in(self):
                return ca.nlpsol_n_out()

            def get_n_out(self):
                return 1

            def get_name_in(self, i):
                return ca.nlpsol_out(i)

            def get_name_out(self, i):
                return "ret"

            def get_sparsity_in(self, i):
                n = ca.nlpsol_out(i)
                if n == "f":
                    return ca.Sparsity.scalar()
                if n in ("x", "lam_x"):
                    return ca.Sparsity.dense(nx)
                if n in ("g", "lam_g"):
                    return ca.Sparsity.dense(ng)
                return ca.Sparsity(0, 0)

            def eval(self, arg):
                self.k += 1
                report(self.k, float(arg[1]))
                return [0]

        return _CB()


def optimise_durations(procedure: Procedure, model: str, *, total_hours: float | None = None,
                       kind: str = "mission", terms: tuple | None = None, group: str = "gravity",
                       min_stop: float = 10 * units.MINUTE, scenario=None, max_iter: int = 60,
                       coil_max: float = 0.0, crit: Criterion | None = None, design: Design | None = None,
                       scheme: str | None = None, extra_ms: float = 0.0, alignment_hours: float | None = None,
                       progress=None, hessian: str = "auto", tol: float = 1e-6) -> DesignResult:
    """Stop durations (and, with ``coil_max`` > 0 T, the coil field of every stop within
    +-coil_max per base axis) minimising the criterion for a fixed total time (default: the
    procedure's), with IPOPT on the exact CasADi expression (gradient and Hessian by AD).
    ``tol``: IPOPT's tolerance on the scaled problem (1e-6 leaves the criterion within a few
    parts per million of the 1e-8 optimum, in about half the iterations)."""
    import casadi as ca
    t_start = time.perf_counter()
    dz = design or Design(model or procedure.estimate, scenario)
    cr = crit or make_criterion(dz, kind, terms, scheme=scheme, extra_ms=extra_ms, alignment_hours=alignment_hours)
    st = structure_of(procedure)
    groups = stop_groups(procedure, group)
    n_g = int(groups.max()) + 1
    counts = np.bincount(groups, minlength=n_g).astype(float)
    total = procedure.duration if total_hours is None else total_hours * units.HOUR
    _check_budget(st.n_stops, st.turn_time, total, min_stop)
    budget = total - st.turn_time
    if coil_max < 0:
        raise InputError(f"the coil limit must be positive, got {coil_max / units.GAUSS:g} G", key="--coil-max")
    x0 = np.array([st.durations[groups == g].mean() for g in range(n_g)])
    x0 *= budget / float(counts @ x0)
    x0 = np.maximum(x0, min_stop)
    x0 *= budget / float(counts @ x0)
    scale = budget / st.n_stops
    design_coil = coil_max > 0
    xd = ca.MX.sym("d", n_g)
    dur = [xd[int(g)] * scale for g in groups]
    if design_coil:
        xc = ca.MX.sym("c", 3 * st.n_stops)
        coils = [xc[3 * k:3 * k + 3] * coil_max for k in range(st.n_stops)]
        c0 = np.clip(st.coils / coil_max, -1, 1).ravel()
        if not np.any(c0):
            c0 = _coil_start(st.n_stops)
        x = ca.vertcat(xd, xc)
    else:
        coils = [ca.DM(c) for c in st.coils]
        x = xd
    # the information as an MX graph of calls to the (cached) segment functions: built in
    # a fraction of a second, and their derivative functions are built once per site and
    # reused by every later design (inlining them as one SX function cost seconds per design)
    info = dz.to_coords_mx(dz.info_mx(st, dur, coils))
    before = cr.value(_inv(dz.info(st)))
    # Jacobi scaling at the start point keeps the solve well conditioned
    I0 = dz.info(st, x0[groups] * 1.0, st.coils if not design_coil else c0.reshape(-1, 3) * coil_max)
    dn = 1.0 / np.sqrt(np.diag(I0))
    Dn = ca.DM(np.diag(dn))
    # (+ 1e-10 I: a floor on the conditioning of the scaled matrix, far below any information)
    In = ca.mtimes([Dn, info, Dn]) + 1e-10 * ca.DM.eye(dz.coords.n)
    if cr.kind == "D":
        idx = cr.idx
        rest = np.setdiff1d(np.arange(dz.coords.n), idx)
        f = (ca.log(ca.det(In[rest.tolist(), rest.tolist()])) - ca.log(ca.det(In))
             + 2.0 * float(np.sum(np.log(dn[idx])))) / len(idx)
    else:
        Wn = dn[:, None] * cr.W * dn[None, :]
        f = cr.c0 + ca.trace(ca.solve(In, ca.DM(Wn)))
    xinit = np.concatenate([x0 / scale, c0]) if design_coil else x0 / scale
    ff = ca.Function("f", [x], [f])
    f0 = float(ff(xinit))
    fs = abs(f0) if f0 != 0 else 1.0
    g = ca.mtimes(ca.DM(counts).T, xd)
    hist = []

    def report(k, fv):
        hist.append(fv * fs)
        if progress:
            progress(k, cr.report(fv * fs))

    opts = {"ipopt.print_level": 0, "ipopt.sb": "yes", "print_time": False, "ipopt.max_iter": max_iter,
            "ipopt.tol": tol, "ipopt.acceptable_tol": 10 * tol}
    if hessian == "lbfgs" or (hessian == "auto" and x.shape[0] > _EXACT_HESSIAN_MAX):
        opts["ipopt.hessian_approximation"] = "limited-memory"
    cb = None
    if progress:
        cb = _Iter(x.shape[0], 1, report)
        opts["iteration_callback"] = cb
    solver = ca.nlpsol("design", "ipopt", {"x": x, "f": f / fs, "g": g}, opts)
    lbx = [min_stop / scale] * n_g + ([-1.0] * (3 * st.n_stops) if design_coil else [])
    ubx = [budget / scale] * n_g + ([1.0] * (3 * st.n_stops) if design_coil else [])
    try:
        sol = solver(x0=xinit, lbx=lbx, ubx=ubx, lbg=budget / scale, ubg=budget / scale)
        xs = np.asarray(sol["x"]).ravel()
    except RuntimeError:            # an evaluation failed (numerically singular information): keep the start
        xs = np.asarray(xinit, dtype=float)
    d = xs[:n_g][groups] * scale
    d *= budget / d.sum()
    cl = xs[n_g:].reshape(-1, 3) * coil_max if design_coil else st.coils
    after = cr.value(_inv(dz.info(st, d, cl)))
    if after > before and total_hours is None and not design_coil:
        d, cl, after = st.durations, st.coils, before         # never return worse than given
    designed = with_durations(procedure, d, cl if design_coil else None)
    what = "stop durations" + (" and coil fields" if design_coil else "")
    designed = replace(designed, name=procedure.name + "-designed", source="",
                       description=f"{procedure.name} with {what} designed for the {cr.label}, "
                                   f"{designed.duration / units.HOUR:.2f} h")
    return DesignResult(designed, d, np.asarray(cl), before, after, cr, int(solver.stats().get("iter_count", 0)),
                        time.perf_counter() - t_start, dz, hist)


def _coil_start(n):
    """A start for the coil fields that is not the symmetric point (zero) of the problem."""
    rng = np.random.default_rng(12345)
    return rng.choice([-0.5, 0.5], size=3 * n)


# ----------------------------------------------------------------------------- sequences

_TURN_ANGLES = (90.0, -90.0, 180.0)


def reachable_attitudes(fixture: str, start=None) -> list:
    """Axis-aligned attitudes the fixture reaches from ``start`` by 90 deg steps: a gimbal
    (outer about U, inner about the IMU x axis) reaches 16, a turntable all 24."""
    start = np.eye(3) if start is None else np.asarray(start, dtype=float)
    seen = [start]
    frontier = [start]
    while frontier:
        nxt = []
        for m in frontier:
            for axis, ang in _moves(fixture, m):
                m2 = _snap(axis_rotation(AXES[axis], math.radians(ang)) @ m)
                if not any(np.allclose(m2, s) for s in seen):
                    seen.append(m2)
                    nxt.append(m2)
        frontier = nxt
    return seen


def _moves(fixture, m):
    axes = ["E", "N", "U"]
    if fixture == "gimbal":
        x = m[:, 0]
        axes = ["U"] + [a for a in ("E", "N") if abs(abs(x @ AXES[a]) - 1) < 1e-9]
    return [(a, ang) for a in axes for ang in _TURN_ANGLES]


def _key(m) -> bytes:
    """Exact key of an axis-aligned attitude (entries -1, 0, 1)."""
    return np.rint(np.asarray(m, dtype=float)).astype(np.int8).tobytes()


def _turned(axis, ang, m, cache):
    """``_snap(R(axis, ang) m)``, cached by the attitude's key."""
    k = ("turned", axis, ang, _key(m))
    if k not in cache:
        cache[k] = _snap(axis_rotation(AXES[axis], math.radians(ang)) @ m)
    return cache[k]


def _path(fixture, a, b, rate, cache):
    """Shortest (in time) list of turns (axis, degrees) from attitude a to b (BFS, <= 3 turns)."""
    kb = _key(b)
    key = (fixture, _key(a), kb)
    if key in cache:
        return cache[key]
    best = None
    layer = [(a, [])]
    for _ in range(3):
        nxt = []
        for m, p in layer:
            for axis, ang in _moves(fixture, m):
                m2 = _turned(axis, ang, m, cache)
                p2 = p + [(axis, ang)]
                if _key(m2) == kb:
                    t = sum(abs(x[1]) for x in p2)
                    if best is None or t < best[0]:
                        best = (t, p2)
                else:
                    nxt.append((m2, p2))
        if best is not None:
            break
        layer = nxt
    cache[key] = None if best is None else best[1]
    return cache[key]


def sequence_procedure(name, fixture, start, stops, rate, estimate, cache=None) -> Procedure:
    """A procedure from a list of (mat_bs, coil_b, duration) stops, the turns between them
    found by :func:`_path`."""
    cache = {} if cache is None else cache
    steps = []
    cur = np.asarray(start, dtype=float)
    for mat, coil, d in stops:
        if not np.allclose(mat, cur):
            p = _path(fixture, cur, mat, rate, cache)
            if p is None:
                raise InputError(f"the {fixture} cannot turn the IMU from '{format_attitude(cur)}' to "
                                 f"'{format_attitude(mat)}'", key="--attitudes",
                                 fix="list attitudes the fixture reaches (a gimbal keeps the IMU x axis level)")
            for axis, ang in p:
                steps.append(Move(axis, math.radians(ang), rate))
            cur = mat
        steps.append(Stop(float(d), tuple(float(v) for v in coil), tuple(np.asarray(mat).ravel())))
    return Procedure(name, tuple(steps), fixture, estimate=estimate, start_attitude=tuple(np.asarray(start).ravel()))


def coil_options(coil_max: float) -> list:
    out = [np.zeros(3)]
    if coil_max > 0:
        for k in range(3):
            for s in (1.0, -1.0):
                v = np.zeros(3)
                v[k] = s * coil_max
                out.append(v)
    return out


def _turn_seg(axis, ang_deg, rate, mat):
    a = AXES[axis]
    ang = math.radians(ang_deg)
    r = math.copysign(rate, ang)
    aa = np.outer(a, a)
    m0t = mat.T
    seg = _Seg(1, F0=m0t @ aa, F1=m0t @ (np.eye(3) - aa), F2=m0t @ (-skew(a)), gim=m0t @ (a * r), rate=r,
               h=round(abs(ang) / rate, 9))
    return seg, _snap(axis_rotation(a, ang) @ mat)


def _turn_args(fixture, a, b, rate, cache):
    """The turn segments from attitude a to b as CasADi arguments (F0, F1, F2, gim, rate, h),
    with their total time; cached."""
    import casadi as ca
    key = ("turn-args", fixture, _key(a), _key(b), rate)
    if key not in cache:
        out, cur, tt = [], a, 0.0
        for axis, ang in _path(fixture, a, b, rate, cache):
            seg, cur = _turn_seg(axis, ang, rate, cur)
            out.append((ca.DM(seg.F0), ca.DM(seg.F1), ca.DM(seg.F2), ca.DM(seg.gim), seg.rate, seg.h))
            tt += seg.h
        cache[key] = (out, tt)
    return cache[key]


class _Prefix:
    """Information of a partial sequence and the state after it (for the greedy search).
    The information and thermal state stay CasADi matrices (summed in C); only
    :meth:`value` converts, once per candidate sequence."""

    def __init__(self, dz, start):
        import casadi as ca
        self.dz = dz
        self.info = ca.DM.zeros(N_COL, N_COL)
        self.lam = ca.DM(start.T)
        self.dlam = ca.DM.zeros(3, 3)
        self.mat = start
        self.turns = 0
        self.turn_time = 0.0

    def extend(self, fixture, mat, coil, dur, rate, cache):
        dz = self.dz
        new = _Prefix.__new__(_Prefix)
        new.dz, new.info, new.lam, new.dlam = dz, self.info, self.lam, self.dlam
        new.turns, new.turn_time = self.turns, self.turn_time
        if _key(mat) != _key(self.mat):
            args, tt = _turn_args(fixture, self.mat, mat, rate, cache)
            for F0, F1, F2, gim, r, h in args:
                out = dz.turn_fn(F0, F1, F2, gim, r, h, new.lam, new.dlam, dz.ell)
                new.info = new.info + out[0]
                new.lam, new.dlam = out[1], out[2]
            new.turns += len(args)
            new.turn_time += tt
        key = ("stop-args", _key(mat))
        if key not in cache:
            import casadi as ca
            cache[key] = ca.DM(mat.T)
        out = dz.stop_fn(cache[key], coil, dur, new.lam, new.dlam, dz.ell)
        new.info = new.info + out[0]
        new.lam, new.dlam = out[1], out[2]
        new.mat = mat
        return new

    def value(self, cr):
        T = self.dz.coords.T
        return cr.value(_inv(T.T @ self.info.full() @ T + np.diag(self.dz.prior_diag)))


def _eval_seq(dz, cr, fixture, start, seq, dur, rate, cache):
    pre = _Prefix(dz, start)
    for m, c in seq:
        pre = pre.extend(fixture, m, c, dur, rate, cache)
    return pre.value(cr), pre


def design_sequence(model: str, *, fixture: str = "gimbal", total_hours: float = 12.0, n_stops: int | None = None,
                    attitudes: list | None = None, start=None, coil_max: float = 0.0,
                    min_stop: float = 10 * units.MINUTE, max_turns: int | None = None,
                    rate: float = 6 * units.DEG, kind: str = "mission", terms=None, scenario=None,
                    scheme: str | None = None, extra_ms: float = 0.0, alignment_hours: float | None = None,
                    passes: int = 3, max_seconds: float = 60.0, max_cpu_seconds: float | None = None,
                    polish: bool = True, progress=None, name: str = "designed", seeds=()) -> DesignResult:
    """Attitude sequence and coil settings (greedy forward selection, then exchange passes
    until no single exchange helps or ``max_seconds`` is spent; see the module docstring),
    then the durations and coil fields by :func:`optimise_durations`. The first stop is in
    the start attitude (the unit is thermally settled there). ``seeds``: known procedures
    of the same fixture (stops scaled to the budget) that compete with the searched sequence
    before the continuous polish (a multi-start: the result is never worse than a seed).
    ``max_cpu_seconds``: a cap in CPU seconds of this process as well (a result that does not
    depend on the machine's load, for documents and tests)."""
    t_start, c_start = time.perf_counter(), time.process_time()
    if fixture not in ("gimbal", "turntable"):
        raise InputError(f"fixture must be gimbal or turntable, got {fixture!r}", key="--fixture")
    if coil_max < 0:
        raise InputError(f"the coil limit must be positive, got {coil_max / units.GAUSS:g} G", key="--coil-max",
                         fix="give the largest field the coil makes along each axis, e.g. --coil-max 2")
    if not (total_hours > 0 and math.isfinite(total_hours)):
        raise InputError(f"the total time must be positive, got {total_hours!r} h", key="--hours")
    start = np.eye(3) if start is None else np.asarray(start, dtype=float)
    reach = reachable_attitudes(fixture, start)
    if attitudes is None:
        cands = reach
    else:
        cands = []
        for a in attitudes:
            a = np.asarray(a, dtype=float)
            if not any(np.allclose(a, r) for r in reach):
                raise InputError(f"the {fixture} cannot reach the attitude '{format_attitude(a)}' from "
                                 f"'{format_attitude(start)}'", key="--attitudes",
                                 fix=("a gimbal keeps the IMU x axis level; " if fixture == "gimbal" else "")
                                 + "list attitudes like 'E N U; -E -N U'")
            cands.append(a)
    total = total_hours * units.HOUR
    if n_stops is None:
        # one stop per 40 min, at least 8 (a model of ~30 terms needs several attitudes), as the budget allows
        n_stops = max(8, int(round(total / (40 * units.MINUTE))))
        n_stops = max(1, min(n_stops, int((total - 0.5 * n_stops * 90 * units.DEG / rate) // min_stop)))
    if n_stops < 1:
        raise InputError(f"the number of stops must be at least 1, got {n_stops}", key="--stops")
    if max_turns is not None and max_turns < 0:
        raise InputError(f"the maximum number of turns must be >= 0, got {max_turns}", key="--max-turns")
    min_turn = 90 * units.DEG / rate
    _check_budget(n_stops, 0.0 if len(cands) == 1 else min_turn, total, min_stop)
    dz = Design(model, scenario)
    cr = make_criterion(dz, kind, terms, scheme=scheme, extra_ms=extra_ms, alignment_hours=alignment_hours)
    opts = [(m, c) for m in cands for c in coil_options(coil_max)]
    cache: dict = {}
    est_turn = 0.6 * (n_stops - 1) * 180 * units.DEG / rate
    dur = max(min_stop, (total - est_turn) / n_stops)
    n_eval = 0
    total_steps = n_stops + passes * n_stops

    def feasible(pre):
        if max_turns is not None and pre.turns > max_turns:
            return False
        return pre.turn_time + n_stops * min_stop <= total

    pre = _Prefix(dz, start).extend(fixture, start, np.zeros(3), dur, rate, cache)
    seq = [(start, np.zeros(3))]
    while len(seq) < n_stops:
        best = None
        for m, c in opts:
            trial = pre.extend(fixture, m, c, dur, rate, cache)
            if not feasible(trial):
                continue
            v = trial.value(cr)
            n_eval += 1
            if best is None or v < best[0]:
                best = (v, (m, c), trial)
        if best is None:
            raise InputError(f"no attitude can follow stop {len(seq)} within the budget "
                             f"({max_turns if max_turns is not None else 'any'} turns, {total_hours:g} h)",
                             key="--max-turns", fix="allow more turns or time, or fewer stops")
        seq.append(best[1])
        pre = best[2]
        if progress:
            progress(len(seq), total_steps, cr.report(best[0]))
    cur_v, _ = _eval_seq(dz, cr, fixture, start, seq, dur, rate, cache)
    done = n_stops
    passes_run, time_limited, improved = 0, False, False
    for _ in range(passes):
        improved = False
        passes_run += 1
        for i in range(1, n_stops):
            if (time.perf_counter() - t_start > max_seconds
                    or (max_cpu_seconds is not None and time.process_time() - c_start > max_cpu_seconds)):
                time_limited = True
                break
            head = _eval_seq(dz, cr, fixture, start, seq[:i], dur, rate, cache)[1]
            for m, c in opts:
                if _key(m) == _key(seq[i][0]) and np.array_equal(c, seq[i][1]):
                    continue
                trial = head.extend(fixture, m, c, dur, rate, cache)
                for mm, cc in seq[i + 1:]:
                    trial = trial.extend(fixture, mm, cc, dur, rate, cache)
                if not feasible(trial):
                    continue
                v = trial.value(cr)
                n_eval += 1
                if v < cur_v * (1 - 1e-9):
                    seq, cur_v, improved = seq[:i] + [(m, c)] + seq[i + 1:], v, True
            done += 1
            if progress:
                progress(done, total_steps, cr.report(cur_v))
        if not improved:
            break
    # equal stops that exactly fill the budget with the actual turns
    p = sequence_procedure(name, fixture, start, [(m, c, dur) for m, c in seq], rate, dz.spec.text, cache)
    tt = structure_of(p).turn_time
    _check_budget(n_stops, tt, total, min_stop)
    p = with_durations(p, np.full(n_stops, (total - tt) / n_stops))
    greedy_v = cr.value(_inv(dz.info(structure_of(p))))
    for sd in seeds:
        if sd.fixture != fixture and not (fixture == "turntable"):
            continue
        st_s = structure_of(sd)
        room = total - st_s.turn_time
        if room < min_stop * st_s.n_stops:
            continue
        q = with_durations(sd, st_s.durations * room / st_s.durations.sum())
        v = cr.value(_inv(dz.info(structure_of(q))))
        if v < greedy_v:
            p, greedy_v = replace(q, estimate=dz.spec.text, fixture=fixture), v
    if polish:
        res = optimise_durations(p, dz.spec.text, total_hours=total_hours, group="stop", min_stop=min_stop,
                                 crit=cr, design=dz, coil_max=coil_max)
        if res.after <= greedy_v:
            p = res.procedure
    p = merge_stops(p)
    p = replace(p, name=name, description=f"designed by rins-cal for the {cr.label}: {p.n_stops} stops, "
                                          f"{p.n_turns} turns, {p.duration / units.HOUR:.2f} h ({fixture})",
                reference="rins-cal design --sequence (greedy forward selection and exchange over attitudes and "
                          "coil settings, then IPOPT on durations and coil fields)")
    st = structure_of(p)
    after = cr.value(_inv(dz.info(st)))
    return DesignResult(p, st.durations, st.coils, greedy_v, after, cr, n_eval, time.perf_counter() - t_start, dz,
                        search={"passes": passes_run, "time_limited": time_limited,
                                "converged": not time_limited and (passes_run < passes or not improved)})


# ----------------------------------------------------------------------------- output

def merge_stops(p: Procedure) -> Procedure:
    """Consecutive stops with the same coil field made one (the same information exactly:
    the thermal state runs on)."""
    steps = []
    for s in p.steps:
        if s.kind == 0 and steps and steps[-1].kind == 0 and np.allclose(steps[-1].field_b, s.field_b):
            steps[-1] = replace(steps[-1], duration=steps[-1].duration + s.duration)
        else:
            steps.append(s)
    return replace(p, steps=tuple(steps))



def procedure_toml(p: Procedure) -> str:
    """A procedure as a TOML file that :func:`rins_cal.procedure.load_procedure` reads back."""
    def q(s):
        return json.dumps(str(s))

    lines = ["[procedure]", f"name = {q(p.name)}", f"description = {q(p.description)}",
             f"reference = {q(p.reference)}", f"fixture = {q(p.fixture)}", f"estimate = {q(p.estimate)}",
             f"start_attitude = {q(format_attitude(p.mat_bs0))}", "steps = ["]
    for s, mat in zip(p.steps, p.attitudes()):
        if s.kind == 0:
            extra = ""
            if any(s.field_b):
                extra = ", field = [" + ", ".join(f'"{v / units.GAUSS:.6g} G"' for v in s.field_b) + "]"
            lines.append(f'  {{stop = "{s.duration:.3f} s"{extra}, attitude = "{format_attitude(mat)}"}},')
        else:
            lines.append(f'  {{turn = "{s.axis} {math.degrees(s.angle):+.6g}", rate = "{math.degrees(s.rate):.6g} deg/s"}},')
    lines.append("]")
    return "\n".join(lines) + "\n"


def step_list(p: Procedure) -> str:
    """A printable step list: step, action, attitude after it, coil field, duration and
    cumulative time."""
    rows = [f"{'#':>3}  {'start':>8}  {'action':<18} {'IMU attitude (x y z)':<22} {'coil field E N U [G]':<22} "
            f"{'duration':>10}  {'end':>8}"]
    t = 0.0
    for i, (s, mat) in enumerate(zip(p.steps, p.attitudes()), 1):
        if s.kind == 0:
            act = "stop"
            att = format_attitude(mat)
            coil = " ".join(f"{v / units.GAUSS:+.2f}" for v in s.field_b) if any(s.field_b) else "off"
            dtxt = f"{s.duration / units.MINUTE:.1f} min"
        else:
            act = f"turn {s.axis} {math.degrees(s.angle):+.0f} deg"
            att = format_attitude(_snap(axis_rotation(AXES[s.axis], s.angle) @ mat))
            coil = "off"
            dtxt = f"{s.duration:.0f} s"
        rows.append(f"{i:>3}  {_hm(t):>8}  {act:<18} {att:<22} {coil:<22} {dtxt:>10}  {_hm(t + s.duration):>8}")
        t += s.duration
    rows.append(f"total {t / units.HOUR:.2f} h: {p.n_stops} stops, {p.n_turns} turns")
    return "\n".join(rows)


def _hm(t):
    m = int(round(t / 60.0))
    return f"{m // 60}:{m % 60:02d}"
