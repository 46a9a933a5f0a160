"""Import IMU logs into the dataset format, and export datasets as logs.

``rins-cal import LOG --mapping MAP.toml -o DATASET.npz`` reads a CSV, TSV, whitespace
text (PSINS's ``[wm vm t]`` layout among them) or HDF5 log as the mapping file says
(columns, units, increments or rates, a time column or a rate, the axis mapping into the
IMU frame, optional encoder and temperature channels, site and date, the procedure that
was run), checks that the numbers can be right, and writes a version 2 dataset
(:mod:`rins_cal.dataset`). ``rins-cal export`` writes a dataset as CSV or in the PSINS
layout together with the mapping that imports it again; the round trip is exact
(increments in rad and m/s, written with the shortest repr that reads back to the same
double). The mapping file is described in ``docs/file-formats.md``.
"""
from __future__ import annotations

import datetime as _dt
import difflib
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from . import earth, units
from .config import InputError, load_toml
from .simulate import ImuData

__all__ = ["Mapping", "load_mapping", "read_log", "import_log", "check_sanity", "export_log", "MAPPING_KEYS",
           "LAYOUTS"]

#: every key of a mapping file: table -> {key: description}; "" is the top level
MAPPING_KEYS: dict[str, dict[str, str]] = {
    "": {"description": "free text, kept in the dataset's meta.source",
         "axes": "the IMU axes x, y, z as signed axes of the log's sensor columns, e.g. [\"+y\", \"-x\", \"+z\"] "
                 "(default [\"+x\", \"+y\", \"+z\"]); applied to gyro and accelerometer alike",
         "procedure": "the calibration procedure that was run: a preset name (rins_cal/presets/procedures) or a "
                      "TOML file (relative to the mapping); its turns give the segment table 'fit' needs, the log "
                      "must start with the procedure"},
    "log": {"format": "csv | tsv | whitespace | psins | hdf5 (default from the file extension: .csv, .tsv/.tab, "
                      ".h5/.hdf5, else whitespace)",
            "header": "text logs: true if the first line after skip_rows names the columns (default true for "
                      "csv/tsv, false for whitespace/psins)",
            "comment": "text logs: lines starting with this are skipped (default \"#\"; \"%\" for psins)",
            "skip_rows": "text logs: lines to skip before the header or the data (default 0)"},
    "time": {"column": "the time-stamp column (a header name, a 1-based column number, or an HDF5 dataset path); "
                       "omit it and give rate for a log without time stamps",
             "unit": "unit of the time column: s, min or h (default s)",
             "rate": "nominal sample rate, e.g. \"100 Hz\"; required without a time column, checked against it "
                     "otherwise",
             "stamp": "end (default) or start: the sample interval that the time stamp closes or opens"},
    "gyro": {"columns": "three columns: the gyro x, y, z of the log (names, 1-based numbers or HDF5 paths; one "
                        "HDF5 path of an (n, 3) dataset also works)",
             "quantity": "increment (angle per sample) or rate (angular rate)",
             "unit": "angle unit of increments (rad, deg, arcsec, mrad, ...) or rate unit of rates (rad/s, "
                     "deg/s, deg/h)"},
    "accel": {"columns": "three columns: the accelerometer x, y, z of the log",
              "quantity": "increment (velocity per sample) or rate (specific force)",
              "unit": "m/s for increments; m/s^2, g, mg or ug for rates"},
    "encoder": {"columns": "two columns: the outer and inner gimbal encoder angles (optional table)",
                "unit": "angle unit: rad, deg, arcsec, ..."},
    "temperature": {"column": "the temperature column (optional table)", "unit": "K or degC"},
    "site": {"latitude": "geodetic latitude, e.g. \"36.35 deg\"", "longitude": "longitude, east positive",
             "height": "height above the WGS-84 ellipsoid, e.g. \"100 m\"",
             "date": "date of the record (TOML date, 2023-01-01), for the geomagnetic field"},
}
_REQUIRED_TABLES = ("site",)
LAYOUTS = ("csv", "psins")
_FORMATS = ("csv", "tsv", "whitespace", "psins", "hdf5")
_PSINS_DEFAULTS = {"gyro": ([1, 2, 3], "increment", "rad"), "accel": ([4, 5, 6], "increment", "m/s"),
                   "time": 7}


@dataclass
class Channel:
    columns: list
    quantity: str = "increment"
    unit: str = "rad"
    factor: float = 1.0
    offset: float = 0.0


@dataclass
class Mapping:
    """A parsed mapping file."""

    source: Path
    format: str | None = None
    header: bool | None = None
    comment: str | None = None
    skip_rows: int = 0
    time_column: object = None
    time_factor: float = 1.0
    rate_hz: float | None = None
    stamp: str = "end"
    gyro: Channel | None = None
    accel: Channel | None = None
    encoder: Channel | None = None
    temperature: Channel | None = None
    axes: list = field(default_factory=lambda: ["+x", "+y", "+z"])
    site: dict = field(default_factory=dict)
    date: str = ""
    procedure: str | None = None
    description: str = ""


# ----------------------------------------------------------------------------- the mapping file

def _hint(word, choices) -> str:
    close = difflib.get_close_matches(word, list(choices), n=1, cutoff=0.6)
    return f"did you mean '{close[0]}'? " if close else ""


def _check_keys(table: dict, name: str, source) -> None:
    known = MAPPING_KEYS[name]
    subtables = set(MAPPING_KEYS) - {""} if name == "" else set()
    for k, v in table.items():
        if k in known or k in subtables:
            continue
        where = f"{name}.{k}" if name else k
        raise InputError(f"unknown key '{where}'", source=source, key=where,
                         fix=f"{_hint(k, list(known) + sorted(subtables))}keys here: "
                             f"{', '.join(sorted(list(known) + sorted(subtables)))} (see docs/file-formats.md)")


def _quantity(text, dim, source, key) -> float:
    try:
        return units.parse_quantity(text, dim)
    except ValueError as exc:
        raise InputError(str(exc), source=source, key=key,
                         fix=f"write '<number> <unit>' with a unit of {dim}: {', '.join(units.units_of(dim))}") from None


def _unit_factor(unit, dims, source, key) -> float:
    if not isinstance(unit, str):
        raise InputError(f"expected a unit name, got {unit!r}", source=source, key=key)
    accepted = [u for d in dims for u in units.units_of(d)]
    if unit not in accepted:
        raise InputError(f"unit {unit!r} is not a unit of {' or '.join(dims)}", source=source, key=key,
                         fix=f"{_hint(unit, accepted)}use one of: {', '.join(accepted)}")
    return units.UNITS[unit]


def _columns(value, count, source, key):
    if isinstance(value, (str, int)) and not isinstance(value, bool):
        value = [value]
    if not isinstance(value, list) or not value or any(isinstance(v, bool) or not isinstance(v, (str, int))
                                                       for v in value):
        raise InputError(f"expected a list of {count} column names or numbers, got {value!r}", source=source, key=key)
    if len(value) not in (1, count):
        raise InputError(f"expected {count} columns, got {len(value)}", source=source, key=key,
                         fix=f"give {count} column names or 1-based numbers")
    for v in value:
        if isinstance(v, int) and v < 1:
            raise InputError(f"column numbers count from 1, got {v}", source=source, key=key)
    return value


def load_mapping(path) -> Mapping:
    """Read and check a mapping file (unknown keys, units, required tables)."""
    path = Path(path)
    if path.is_dir():
        raise InputError("is a directory, not a mapping file", source=path, fix="give the .toml mapping file")
    doc = load_toml(path)
    _check_keys(doc, "", path)
    for name in MAPPING_KEYS:
        if name and name in doc:
            if not isinstance(doc[name], dict):
                raise InputError(f"'{name}' must be a table ([{name}])", source=path, key=name)
            _check_keys(doc[name], name, path)
    for name in _REQUIRED_TABLES:
        if name not in doc:
            raise InputError(f"the [{name}] table is missing", source=path, key=name,
                             fix="add [site] with latitude, longitude, height and date")
    m = Mapping(source=path)
    log = doc.get("log", {})
    m.format = log.get("format")
    if m.format is not None and m.format not in _FORMATS:
        raise InputError(f"format {m.format!r} is not known", source=path, key="log.format",
                         fix=f"{_hint(str(m.format), _FORMATS)}use one of: {', '.join(_FORMATS)}")
    m.header = log.get("header")
    if m.header is not None and not isinstance(m.header, bool):
        raise InputError(f"expected true or false, got {m.header!r}", source=path, key="log.header")
    m.comment = log.get("comment")
    m.skip_rows = log.get("skip_rows", 0)
    if isinstance(m.skip_rows, bool) or not isinstance(m.skip_rows, int) or m.skip_rows < 0:
        raise InputError(f"expected a whole number >= 0, got {m.skip_rows!r}", source=path, key="log.skip_rows")
    psins = m.format == "psins"
    t = doc.get("time", {})
    m.time_column = t.get("column", _PSINS_DEFAULTS["time"] if psins else None)
    if m.time_column is not None:
        _columns(m.time_column, 1, path, "time.column")
    m.time_factor = _unit_factor(t.get("unit", "s"), ("time",), path, "time.unit")
    if "rate" in t:
        m.rate_hz = _quantity(t["rate"], "frequency", path, "time.rate")
        if not (m.rate_hz > 0 and math.isfinite(m.rate_hz)):
            raise InputError(f"the rate must be positive, got {t['rate']!r}", source=path, key="time.rate")
    m.stamp = t.get("stamp", "end")
    if m.stamp not in ("end", "start"):
        raise InputError(f"stamp {m.stamp!r} is neither 'end' nor 'start'", source=path, key="time.stamp")
    if m.time_column is None and m.rate_hz is None:
        raise InputError("the log has neither a time column nor a rate", source=path, key="time",
                         fix="add [time] column = \"...\" (the time stamps) or rate = \"100 Hz\"")
    for name, dims in (("gyro", {"increment": ("angle",), "rate": ("rate",)}),
                       ("accel", {"increment": ("velocity",), "rate": ("acceleration",)})):
        tab = doc.get(name)
        if tab is None and psins:
            cols, q, u = _PSINS_DEFAULTS[name]
            tab = {"columns": cols, "quantity": q, "unit": u}
        if tab is None:
            raise InputError(f"the [{name}] table is missing", source=path, key=name,
                             fix=f"add [{name}] with columns, quantity and unit")
        for k in ("columns", "quantity", "unit"):
            if k not in tab:
                raise InputError("required key is missing", source=path, key=f"{name}.{k}",
                                 fix=f"add {k} = ... ({MAPPING_KEYS[name][k]})")
        q = tab["quantity"]
        if not (isinstance(q, str) and q in dims):
            raise InputError(f"quantity {q!r} is neither 'increment' nor 'rate'", source=path, key=f"{name}.quantity",
                             fix=f"{_hint(str(q), dims)}use increment or rate")
        f = _unit_factor(tab["unit"], dims[q], path, f"{name}.unit")
        setattr(m, name, Channel(_columns(tab["columns"], 3, path, f"{name}.columns"), q, tab["unit"], f))
    if "encoder" in doc:
        e = doc["encoder"]
        if "columns" not in e:
            raise InputError("required key is missing", source=path, key="encoder.columns")
        m.encoder = Channel(_columns(e["columns"], 2, path, "encoder.columns"), "angle", e.get("unit", "rad"),
                            _unit_factor(e.get("unit", "rad"), ("angle",), path, "encoder.unit"))
    if "temperature" in doc:
        e = doc["temperature"]
        if "column" not in e:
            raise InputError("required key is missing", source=path, key="temperature.column")
        unit = e.get("unit", "K")
        if unit not in ("K", "degC"):
            raise InputError(f"temperature unit {unit!r} is neither 'K' nor 'degC'", source=path,
                             key="temperature.unit", fix=f"{_hint(str(unit), ('K', 'degC'))}use K or degC")
        m.temperature = Channel(_columns(e["column"], 1, path, "temperature.column"), "temperature", unit, 1.0,
                                units.ZERO_CELSIUS if unit == "degC" else 0.0)
    m.axes = doc.get("axes", m.axes)
    _axis_matrix(m.axes, path)
    s = doc["site"]
    for k in ("latitude", "longitude", "height", "date"):
        if k not in s:
            raise InputError("required key is missing", source=path, key=f"site.{k}",
                             fix=f"add {k} = ... ({MAPPING_KEYS['site'][k]})")
    lat = _quantity(s["latitude"], "angle", path, "site.latitude")
    if abs(lat) > math.pi / 2:
        raise InputError(f"latitude {s['latitude']!r} is outside -90 .. 90 deg", source=path, key="site.latitude")
    m.site = {"lat": lat, "lon": _quantity(s["longitude"], "angle", path, "site.longitude"),
              "alt": _quantity(s["height"], "length", path, "site.height")}
    d = s["date"]
    if isinstance(d, str):
        try:
            d = _dt.date.fromisoformat(d)
        except ValueError:
            d = None
    if not isinstance(d, _dt.date):
        raise InputError(f"expected a date like 2023-01-01, got {s['date']!r}", source=path, key="site.date")
    m.date = d.isoformat()[:10]
    m.procedure = doc.get("procedure")
    if m.procedure is not None and not isinstance(m.procedure, str):
        raise InputError(f"expected a preset name or a file name, got {m.procedure!r}", source=path, key="procedure")
    m.description = str(doc.get("description", ""))
    return m


def _axis_matrix(axes, source) -> np.ndarray:
    """The signed permutation M with imu = M @ log (rows: IMU axes)."""
    if not (isinstance(axes, list) and len(axes) == 3 and all(isinstance(a, str) for a in axes)):
        raise InputError(f"expected three signed axes like [\"+x\", \"-z\", \"+y\"], got {axes!r}", source=source,
                         key="axes")
    mat = np.zeros((3, 3))
    for i, a in enumerate(axes):
        a = a.strip()
        if len(a) != 2 or a[0] not in "+-" or a[1] not in "xyz":
            raise InputError(f"axis {a!r} is not a signed axis", source=source, key="axes",
                             fix="write each as +x, -x, +y, -y, +z or -z (the log's axis that is this IMU axis)")
        mat[i, "xyz".index(a[1])] = 1.0 if a[0] == "+" else -1.0
    if not np.allclose(np.abs(mat).sum(axis=0), 1.0):
        raise InputError(f"axes {axes!r} use a log axis twice", source=source, key="axes",
                         fix="each of the log's x, y, z must appear once")
    return mat


# ----------------------------------------------------------------------------- reading the log

def _format_of(log: Path, m: Mapping) -> str:
    if m.format:
        return m.format
    ext = log.suffix.lower()
    return {".csv": "csv", ".tsv": "tsv", ".tab": "tsv", ".h5": "hdf5", ".hdf5": "hdf5", ".he5": "hdf5"}.get(
        ext, "whitespace")


def _wanted(m: Mapping) -> list[tuple[str, list]]:
    out = [("gyro", m.gyro.columns), ("accel", m.accel.columns)]
    if m.time_column is not None:
        out.append(("time", [m.time_column] if not isinstance(m.time_column, list) else m.time_column))
    if m.encoder:
        out.append(("encoder", m.encoder.columns))
    if m.temperature:
        out.append(("temperature", m.temperature.columns))
    return out


def read_log(log, m: Mapping) -> dict[str, np.ndarray]:
    """The channels of the log as float64 arrays, ``{"gyro": (n, 3), "accel": (n, 3),
    "time": (n,), ...}``, in the log's own units and axes."""
    log = Path(log)
    if log.is_dir():
        raise InputError("is a directory, not a log file", source=log, fix="give the log file itself")
    if not log.is_file():
        raise InputError("log file not found", source=log, fix="check the path")
    fmt = _format_of(log, m)
    if fmt == "hdf5":
        return _read_hdf5(log, m)
    return _read_text(log, m, fmt)


def _read_text(log: Path, m: Mapping, fmt: str) -> dict:
    import pandas as pd

    header = m.header if m.header is not None else fmt in ("csv", "tsv")
    comment = m.comment if m.comment is not None else ("%" if fmt == "psins" else "#")
    sep = {"csv": ",", "tsv": "\t"}.get(fmt, r"\s+")
    wanted = _wanted(m)
    try:
        with open(log, "r", encoding="utf-8", errors="strict") as fh:
            for _ in range(m.skip_rows):
                fh.readline()
            first = fh.readline()
            while first and (first.startswith(comment) or not first.strip()):
                first = fh.readline()
    except UnicodeDecodeError:
        raise InputError("not a text file", source=log, fix="give a CSV/TSV/text log, or set [log] format = 'hdf5'") \
            from None
    if not first:
        raise InputError("the log has no data", source=log)
    import re
    names = [c.strip() for c in (re.split(r"\s+", first.strip()) if sep == r"\s+" else first.rstrip("\r\n").split(sep))]
    index = {}
    for chan, cols in wanted:
        for c in cols:
            if isinstance(c, int):
                if c > len(names):
                    raise InputError(f"column {c} is not in the log: its lines have {len(names)} columns",
                                     source=m.source, key=f"{chan}.column{'s' if chan != 'time' else ''}",
                                     fix=f"column numbers count from 1 to {len(names)}")
                index[c] = c - 1
            else:
                if not header:
                    raise InputError(f"column {c!r} is named, but the log has no header line", source=m.source,
                                     key=f"{chan}.columns", fix="give 1-based column numbers, or set [log] header = true")
                if c not in names:
                    raise InputError(f"column {c!r} is not in the log", source=m.source, key=f"{chan}.columns",
                                     fix=f"{_hint(c, names)}the log's columns: {', '.join(names)}")
                index[c] = names.index(c)
    use = sorted(set(index.values()))
    try:
        df = pd.read_csv(log, sep=sep, header=None, skiprows=m.skip_rows + (1 if header else 0) +
                         _leading_comment_lines(log, m.skip_rows, comment), comment=comment,
                         usecols=use if len(use) < len(names) else None, engine="c", memory_map=True,
                         skip_blank_lines=True)
        if len(use) == len(names) and df.shape[1] != len(names):
            raise pd.errors.ParserError(f"{df.shape[1]} fields, the first line {len(names)}")
        df = df.iloc[:, use] if len(use) < df.shape[1] else df
        for j, dt in enumerate(df.dtypes):
            if dt != np.float64:
                col = df.iloc[:, j]
                if dt.kind in "iu":
                    continue
                bad = pd.to_numeric(col, errors="coerce").isna() & col.notna()
                r = int(np.flatnonzero(bad.to_numpy())[0]) if bad.any() else 0
                raise ValueError(f"column {names[use[j]]!r}, data row {r + 1}: {col.iloc[r]!r}")
    except (pd.errors.ParserError, ValueError) as exc:
        line = _ragged_line(log, len(names), sep, comment)
        if line is None and not isinstance(exc, pd.errors.ParserError):
            raise InputError(f"the log has values that are not numbers ({exc})", source=log,
                             fix="check the columns the mapping names; every value must be a number") from None
        raise InputError(f"the log cannot be parsed: {line or str(exc).strip()}", source=log,
                         fix="check [log] format and that every line has the same number of fields") from None
    pos = {c: j for j, c in enumerate(use)}
    arr = df.to_numpy(dtype=np.float64)
    out = {}
    for chan, cols in wanted:
        idx = [pos[index[c]] for c in cols]
        out[chan] = arr[:, idx] if chan != "time" and chan != "temperature" else arr[:, idx[0]]
    out["_names"] = {chan: [names[index[c]] for c in cols] for chan, cols in wanted}
    return out


def _ragged_line(log, width, sep, comment):
    """The first data line whose number of fields is not ``width`` (error path only)."""
    import re

    with open(log, "r", encoding="utf-8") as fh:
        for i, line in enumerate(fh, 1):
            s = line.strip()
            if not s or s.startswith(comment):
                continue
            k = len(re.split(r"\s+", s)) if sep == r"\s+" else len(line.rstrip("\r\n").split(sep))
            if k != width:
                return f"line {i} has {k} fields, the first line {width}"
    return None


def _leading_comment_lines(log, skip, comment) -> int:
    """Comment or blank lines between the skipped rows and the header (pandas skips the
    ones after it)."""
    n = 0
    with open(log, "r", encoding="utf-8") as fh:
        for _ in range(skip):
            fh.readline()
        for line in fh:
            if line.startswith(comment) or not line.strip():
                n += 1
            else:
                break
    return n


def _read_hdf5(log: Path, m: Mapping) -> dict:
    try:
        import h5py
    except ImportError:  # pragma: no cover - h5py is a dependency
        raise InputError("reading HDF5 logs needs h5py", source=log, fix="pip install h5py") from None
    out, names = {}, {}
    try:
        fh = h5py.File(log, "r")
    except OSError as exc:
        raise InputError(f"not an HDF5 file ({exc})", source=log, fix="set [log] format to the log's format") from None
    with fh:
        datasets = []
        fh.visititems(lambda name, obj: datasets.append(name) if isinstance(obj, h5py.Dataset) else None)
        for chan, cols in _wanted(m):
            width = {"gyro": 3, "accel": 3, "encoder": 2}.get(chan, 1)
            parts = []
            for c in cols:
                path, _, col = str(c).partition(":")
                path = path.strip("/")
                if path not in datasets:
                    raise InputError(f"dataset {path!r} is not in the HDF5 log", source=m.source, key=f"{chan}.columns",
                                     fix=f"{_hint(path, datasets)}its datasets: {', '.join(datasets)}")
                a = np.asarray(fh[path][()], dtype=np.float64)
                if col:
                    a = a[:, int(col) - 1]
                parts.append(a.reshape(len(a), -1))
            a = np.hstack(parts)
            if a.shape[1] != width:
                raise InputError(f"{cols} gives {a.shape[1]} columns, {chan} needs {width}", source=m.source,
                                 key=f"{chan}.columns", fix="name one dataset per axis, or one (n, 3) dataset")
            out[chan] = a if width > 1 else a[:, 0]
            names[chan] = [str(c) for c in cols]
    lens = {len(v) for v in out.values()}
    if len(lens) != 1:
        raise InputError(f"the HDF5 datasets have different lengths {sorted(lens)}", source=log,
                         fix="name datasets of one record")
    out["_names"] = names
    return out


# ----------------------------------------------------------------------------- building the dataset

def _first_bad(a) -> int:
    return int(np.flatnonzero(~np.isfinite(a).reshape(len(a), -1).all(axis=1))[0])


def build_data(cols: dict, m: Mapping, log) -> ImuData:
    """Units, axes, time and the meta of the imported dataset (no sanity checks yet)."""
    names = cols.get("_names", {})
    n = len(cols["gyro"])
    if n < 2:
        raise InputError(f"the log has {n} sample(s)", source=log, fix="give a log of at least two samples")
    for chan in ("gyro", "accel", "time", "encoder", "temperature"):
        if chan in cols and not np.isfinite(cols[chan]).all():
            r = _first_bad(cols[chan])
            bad = np.atleast_1d(cols[chan][r])
            j = int(np.flatnonzero(~np.isfinite(bad))[0])
            raise InputError(f"{chan} value {bad[j]} in data row {r + 1} (column {names.get(chan, ['?'] * 3)[j]!r}) "
                             f"is not a finite number", source=log, key=f"{chan}.columns",
                             fix="repair or cut the bad samples; NaN and inf are never imported")
    rate = m.rate_hz
    t_stamp = None
    origin = None
    if "time" in cols:
        t = cols["time"] * m.time_factor
        d = np.diff(t)
        bad = np.flatnonzero(d <= 0)
        if bad.size:
            k = int(bad[0])
            raise InputError(f"time stamps are not strictly increasing: data row {k + 2} has {cols['time'][k + 1]!r}, "
                             f"row {k + 1} {cols['time'][k]!r}", source=log, key="time.column",
                             fix="sort the log by time and remove repeated rows")
        rate_t = 1.0 / float(np.median(d))
        if rate is None:
            rate = float(round(rate_t)) if abs(rate_t - round(rate_t)) < 1e-6 * rate_t else rate_t
        elif abs(rate_t / rate - 1.0) > 1e-3:
            raise InputError(f"the time stamps say {rate_t:.6g} Hz, the mapping {rate:g} Hz", source=m.source,
                             key="time.rate", fix="correct the rate (or the time unit), or leave the rate out")
        if m.stamp == "start":
            t = t + 1.0 / rate
        origin = math.floor((t[0] - 1.0 / rate) * rate + 0.5) / rate
        t_stamp = t - origin if origin != 0.0 else t
    dt = 1.0 / rate
    if m.gyro.quantity == "rate" or m.accel.quantity == "rate":
        interval = np.full(n, dt) if t_stamp is None else np.concatenate([[dt], np.diff(t_stamp)])
    M = _axis_matrix(m.axes, m.source)

    def sensor(ch: Channel, raw):
        x = raw if ch.factor == 1.0 else raw * ch.factor
        if ch.quantity == "rate":
            x = x * interval[:, None]
        if not np.array_equal(M, np.eye(3)):
            x = x @ M.T   # signed permutation: exact
        return np.ascontiguousarray(x)

    dtheta = sensor(m.gyro, cols["gyro"])
    dv = sensor(m.accel, cols["accel"])
    enc = None
    if m.encoder is not None:
        enc = np.ascontiguousarray(cols["encoder"] * m.encoder.factor)
    temp = None
    if m.temperature is not None:
        temp = cols["temperature"] + m.temperature.offset
    meta = {"site": m.site, "date": m.date, "rate_hz": rate, "duration": n / rate,
            "source": {"log": str(log), "mapping": str(m.source), "columns": names, "axes": list(m.axes),
                       "gyro": f"{m.gyro.quantity} [{m.gyro.unit}]", "accel": f"{m.accel.quantity} [{m.accel.unit}]",
                       "time_origin": origin, "description": m.description}}
    if m.procedure:
        _add_procedure(meta, m, n, rate)
    return ImuData(dtheta, dv, None, None, None, rate, meta, t_stamp=t_stamp, encoder=enc, temperature=temp)


def _add_procedure(meta: dict, m: Mapping, n: int, rate: float) -> None:
    from .config import provenance
    from .procedure import load_procedure

    name = m.procedure
    cand = (m.source.parent / name)
    proc = load_procedure(cand if cand.is_file() else name)
    tl = proc.timeline()
    span = n / rate
    if abs(tl.end - span) > 1.5 / rate:
        raise InputError(f"the log is {span:g} s long, the procedure {proc.name!r} {tl.end:g} s", source=m.source,
                         key="procedure", fix="cut the log to the procedure (it must start with it), or name the "
                                              "procedure that was run")
    meta["procedure"] = proc.to_dict()
    meta["scheme"] = {"name": proc.name, "source": provenance(proc.source), "turns": [], "frame": "nav",
                      "start_stop": 0.0, "procedure": True}
    meta["stop_attitudes"] = [np.asarray(mm).tolist() for mm in tl.stop_mats]
    meta["segments"] = {"t0": tl.t0.tolist(), "duration": tl.duration.tolist(), "axis_b": tl.axis_b.tolist(),
                        "rate": tl.rate.tolist(), "kind": tl.kind.tolist(), "turn": tl.turn.tolist(),
                        "label": tl.label.tolist(), "mat_bs0": tl.mat_bs0.tolist()}
    if tl.field_b is not None:
        meta["segments"]["field_b"] = np.asarray(tl.field_b, dtype=float).tolist()


# ----------------------------------------------------------------------------- sanity

#: what a wrong scale usually is: (factor of the measured over the expected magnitude, advice)
def _scale_suspects(rate_hz: float, sensor: str) -> list[tuple[float, str]]:
    if sensor == "gyro":
        return [(1 / units.DEG, "the values look like degrees: set gyro.unit to an angle/rate in deg"),
                (units.DEG, "the values look like radians: set gyro.unit to rad or rad/s"),
                (rate_hz, "the values look like rates: set gyro.quantity = 'rate'"),
                (1 / rate_hz, "the values look like increments: set gyro.quantity = 'increment'"),
                (rate_hz / units.DEG, "the values look like rates in deg/s: quantity = 'rate', unit = 'deg/s'"),
                (1 / units.ARCSEC, "the values look like arcsec: set gyro.unit = 'arcsec'"),
                (units.HOUR, "the values look like deg/h or per-hour rates: check gyro.unit"),
                (1 / units.HOUR, "the values look like per-second rates: check gyro.unit")]
    return [(1 / units.G0, "the values look like g: set accel.quantity = 'rate', accel.unit = 'g'"),
            (units.G0, "the values look like m/s^2 taken for g: set accel.unit = 'm/s^2'"),
            (rate_hz, "the values look like specific force: set accel.quantity = 'rate'"),
            (1 / rate_hz, "the values look like increments: set accel.quantity = 'increment'"),
            (rate_hz / units.G0, "the values look like g: set accel.quantity = 'rate', accel.unit = 'g'"),
            (1000.0, "the values look like mm/s or mg: check accel.unit")]


def check_sanity(data: ImuData, source=None, *, scale: bool = True) -> list[str]:
    """Refuse data that cannot be right (all zero, constant, a scale that gravity and the
    Earth rate contradict); returns notes. Gravity and the Earth rate fix the scale: on a
    static base the median over 10 s blocks of the magnitude of the mean specific force is
    g and, when at least a fifth of the record is in stops, the 20th percentile of that of
    the mean angular rate is the Earth rate, 7.29e-5 rad/s (accepted within a factor of 4
    for the gyros, 10 % for the accelerometers)."""
    notes = []
    for name, a in (("gyro", data.dtheta), ("accel", data.dv)):
        if not np.any(a):
            raise InputError(f"every {name} value is zero", source=source, key=f"{name}.columns",
                             fix="check that the mapping names the sensor's columns, and that the log holds data")
        if np.all(a == a[0]):
            raise InputError(f"the {name} values are constant (every row {a[0].tolist()})", source=source,
                             key=f"{name}.columns", fix="a live sensor has noise: check the columns and the log")
    if not scale:
        return ["scale check skipped (--no-scale-check)"]
    n = data.n
    block = max(1, min(int(round(10.0 * data.rate_hz)), n // 10 or 1))
    nb = n // block
    T = block / data.rate_hz
    g = float(np.linalg.norm(earth.gravity_n(data.meta["site"]["lat"], data.meta["site"]["alt"])))
    for name, a, expected, tol, q in (("accel", data.dv, g, 1.1, 50), ("gyro", data.dtheta, earth.RATE, 4.0, 20)):
        sums = a[:nb * block].reshape(nb, block, 3).sum(axis=1)
        mag = float(np.percentile(np.linalg.norm(sums, axis=1), q)) / T
        ratio = mag / expected
        if not (1.0 / tol <= ratio <= tol):
            what = "specific force" if name == "accel" else "angular rate"
            ref = f"gravity {g:.4g} m/s^2" if name == "accel" else f"the Earth rate {earth.RATE:.4g} rad/s"
            near = sorted((abs(math.log(ratio / f)), txt) for f, txt in _scale_suspects(data.rate_hz, name)
                          if abs(math.log(ratio / f)) < math.log(1.3))
            advice = "; or ".join(dict.fromkeys(txt for _, txt in near[:2])) or "check the unit and the quantity"
            raise InputError(f"the {name} scale cannot be right: the {'median' if q == 50 else '20 % quantile of the'} {what} over "
                             f"{T:g} s blocks is "
                             f"{mag:.4g} SI, {ratio:.4g} times {ref}", source=source, key=f"{name}.unit",
                             fix=f"{advice} (a unit on a moving base, or a gyro far worse than the Earth rate, "
                                 f"may pass --no-scale-check)")
        notes.append(f"{name} scale: {'median |f|' if name == 'accel' else '20 % quantile of |w|'} = {ratio:.4f} x "
                     f"{'g' if name == 'accel' else 'Earth rate'}")
    return notes


def import_log(log, mapping, output, *, force: bool = False, scale_check: bool = True):
    """Read ``log`` as ``mapping`` says, check it, and write the dataset ``output``.
    Returns ``(path, data, notes)``. Nothing is written when a check fails."""
    from .dataset import write_dataset
    from .outputs import check_outputs

    output = Path(output)
    if output.suffix != ".npz":
        output = output.with_suffix(output.suffix + ".npz") if output.suffix else output.with_suffix(".npz")
    check_outputs([output], force)
    m = load_mapping(mapping)
    cols = read_log(log, m)
    data = build_data(cols, m, log)
    notes = check_sanity(data, log, scale=scale_check)
    path = write_dataset(output, data, overwrite=force)
    return path, data, notes


# ----------------------------------------------------------------------------- export

def export_log(data: ImuData, path, *, layout: str = "csv", mapping_path=None, dataset_name: str = "",
               overwrite: bool = False):
    """Write ``data`` as a log (``layout`` csv: header ``t, dtheta_x..z, dv_x..z`` [+ encoder,
    temperature]; psins: whitespace ``wm(3) vm(3) t`` without header) and the mapping that
    imports it again (``mapping_path``, default the log's name with ``.toml``). Values are
    SI increments written with the shortest repr that reads back bit-identical."""
    from .outputs import atomic_write, atomic_write_text, check_outputs

    if layout not in LAYOUTS:
        raise InputError(f"layout {layout!r} is not known", key="--layout", fix=f"use one of {', '.join(LAYOUTS)}")
    path = Path(path)
    mapping_path = Path(mapping_path) if mapping_path else path.with_suffix(".toml")
    check_outputs([path, mapping_path], overwrite)
    t = data.time
    cols = {"t": t}
    for i, ax in enumerate("xyz"):
        cols[f"dtheta_{ax}"] = data.dtheta[:, i]
    for i, ax in enumerate("xyz"):
        cols[f"dv_{ax}"] = data.dv[:, i]
    if layout == "psins":
        cols = {k: cols[k] for k in ["dtheta_x", "dtheta_y", "dtheta_z", "dv_x", "dv_y", "dv_z", "t"]}
    if data.encoder is not None:
        cols["encoder_outer"] = data.encoder[:, 0]
        cols["encoder_inner"] = data.encoder[:, 1]
    if data.temperature is not None:
        cols["temperature"] = data.temperature
    names = list(cols)
    col = (lambda k: f'"{k}"') if layout == "csv" else (lambda k: str(names.index(k) + 1))
    site = data.meta["site"]
    lines = [f"# mapping of {path.name}, exported by rins-cal export from {dataset_name or 'a dataset'}",
             f"# import again: rins-cal import {path.name} --mapping {mapping_path.name} -o DATASET.npz", "",
             f'description = "exported from {dataset_name}"']
    proc = (data.meta.get("procedure") or {})
    src = str(proc.get("source", ""))
    if src.startswith("preset:procedures/"):
        lines.append(f'procedure = "{src.split("/", 1)[1]}"')
    elif src and Path(src).is_file():
        lines.append(f'procedure = "{Path(src).resolve()}"')
    lines += ["axes = [\"+x\", \"+y\", \"+z\"]", "", "[log]", f'format = "{layout}"', "",
              "[time]", f"column = {col('t')}", 'unit = "s"', f'rate = "{float(data.rate_hz)!r} Hz"', "",
              "[gyro]", "columns = [" + ", ".join(col(f"dtheta_{a}") for a in "xyz") + "]",
              'quantity = "increment"', 'unit = "rad"', "",
              "[accel]", "columns = [" + ", ".join(col(f"dv_{a}") for a in "xyz") + "]",
              'quantity = "increment"', 'unit = "m/s"', ""]
    if data.encoder is not None:
        lines += ["[encoder]", f"columns = [{col('encoder_outer')}, {col('encoder_inner')}]", 'unit = "rad"', ""]
    if data.temperature is not None:
        lines += ["[temperature]", f"column = {col('temperature')}", 'unit = "K"', ""]
    lines += ["[site]", f'latitude = "{float(site["lat"])!r} rad"', f'longitude = "{float(site["lon"])!r} rad"',
              f'height = "{float(site["alt"])!r} m"', f"date = {str(data.meta.get('date', '2000-01-01'))[:10]}", ""]
    sep = "," if layout == "csv" else " "
    head = sep.join(names) + "\n" if layout == "csv" else ""
    atomic_write(path, lambda fh: _write_rows(fh, [np.asarray(v, dtype=np.float64) for v in cols.values()], sep, head),
                 binary=False)
    atomic_write_text(mapping_path, "\n".join(lines))
    return path, mapping_path


_ROWS_PER_BLOCK = 65536


def _write_rows(fh, columns: list, sep: str, head: str) -> None:
    """Rows of the columns' values, each the shortest text that reads back to the same double
    (Python's float repr, as ``pandas.to_csv`` writes them), block by block: about 3x faster
    than ``DataFrame.to_csv`` and ``np.savetxt``, with bounded memory."""
    fh.write(head)
    n = len(columns[0]) if columns else 0
    rep = float.__repr__
    for a in range(0, n, _ROWS_PER_BLOCK):
        b = min(n, a + _ROWS_PER_BLOCK)
        text = [map(rep, c[a:b].tolist()) if not np.isnan(c[a:b]).any() else   # NaN as an empty field
                ("" if x != x else rep(x) for x in c[a:b].tolist()) for c in columns]
        fh.write("\n".join(map(sep.join, zip(*text))))
        fh.write("\n")


# ----------------------------------------------------------------------------- docs

_BEGIN = "<!-- BEGIN generated: mapping file (python -m rins_cal.dataset docs/file-formats.md) -->"
_END = "<!-- END generated: mapping file -->"


def render_mapping_markdown(root=None) -> str:
    """The mapping-file section of docs/file-formats.md: the key table (from
    :data:`MAPPING_KEYS`), the worked example (the shipped ``datasets/example-mapping.toml``
    verbatim) and what importing it prints (run here)."""
    import contextlib
    import io
    import tempfile

    root = Path(root) if root else Path(__file__).resolve().parents[1]
    example = (root / "datasets" / "example-mapping.toml").read_text(encoding="utf-8").rstrip()
    head = (root / "datasets" / "example-log.csv").read_text(encoding="utf-8").splitlines()[:4]
    out = [_BEGIN, "", "## Mapping file of `rins-cal import`", "",
           "`rins-cal import LOG --mapping MAP.toml -o DATASET.npz` reads a log as the mapping says and "
           "writes a version 2 dataset. Read strictly: an unknown key is refused with the nearest known one "
           "(\"did you mean\"), a unit of the wrong kind, a column that is not in the log, a log or mapping "
           "that is a directory: exit status 2, a message naming the file, the key (or the data row) and the "
           "fix, and no output file. Column references are header names, 1-based column numbers, or (HDF5) "
           "dataset paths, `path:j` for column j of a 2-D dataset.", "",
           "| key | meaning |", "|---|---|"]
    for table, keys in MAPPING_KEYS.items():
        for k, text in keys.items():
            out.append(f"| `{table + '.' if table else ''}{k}` | {text} |")
    out += ["", "Required: `[site]`, `[gyro]` and `[accel]` (implied by `format = \"psins\"`: columns 1-3 `wm` "
            "in rad, 4-6 `vm` in m/s, 7 `t` in s, whitespace, no header, `%` comments), and a time column or "
            "a rate. The time stamps become `t_stamp` counted from the start of the record (the log time "
            "of t = 0, rounded to a whole sample, is kept in `meta.source.time_origin`). Rates are "
            "integrated over each sample interval (from the time stamps; the nominal interval for the first "
            "sample or without them). The axis mapping is a signed permutation, applied exactly.", "",
            "Checks that refuse the data (exit 2, nothing written): NaN or inf anywhere (the data row and "
            "column named); time stamps not strictly increasing; a rate that the time stamps contradict; "
            "a sensor that is all zero or constant; a scale that gravity and the Earth rate contradict "
            "(the median over 10 s blocks of |mean specific force| must be g within 10 %, the 20 % quantile "
            "of |mean angular rate| the Earth rate within a factor 4; the message says what the values look "
            "like: degrees for radians, rates for increments, g for m/s^2, ...; `--no-scale-check` for a "
            "moving base); a procedure whose length is not the log's.", "",
            "`rins-cal export DATASET -o LOG [--layout csv|psins]` writes the increments (rad, m/s), the time "
            "stamps and the optional channels, with the shortest decimal that reads back to the same double, "
            "and beside the log the mapping that imports it again: export then import gives bit-identical "
            "increments, and the same calibration from `fit` (tested). The rows are written block by block "
            "with Python's shortest float repr (about 3x faster than `DataFrame.to_csv`, measured side by side "
            "by `benchmarks/bench_import.py`).", "",
            "### Worked example", "",
            "`datasets/example-log.csv` (made by `datasets/make_example_log.py`) is a 5 min, 10 Hz log as a "
            "foreign logger writes it: receiver time, gyro rates in deg/s and specific force in g on the "
            "logger's axes, temperature in degrees Celsius. Its first lines:", "", "```text", *head, "```", "",
            "The mapping `datasets/example-mapping.toml`:", "", "```toml", example, "```", ""]
    from .dataset import read_dataset

    with tempfile.TemporaryDirectory() as tmp:
        buf = io.StringIO()
        with contextlib.redirect_stdout(buf):
            path, data, notes = import_log(root / "datasets" / "example-log.csv",
                                           root / "datasets" / "example-mapping.toml", Path(tmp) / "example.npz")
        d = read_dataset(path)
        members = [k for k in ("dtheta", "dv", "t_stamp", "encoder", "temperature") if getattr(d, k) is not None]
    out += ["```console", "$ rins-cal import datasets/example-log.csv --mapping datasets/example-mapping.toml "
            "-o example.npz",
            f"imported datasets/example-log.csv: {d.n} samples at {d.rate_hz:g} Hz ({d.n / d.rate_hz / 3600:.4g} h), "
            f"with t_stamp, temperature", *[f"  {x}" for x in notes], "wrote example.npz", "```", "",
            f"The dataset holds the members {', '.join(f'`{m}`' for m in members)}; the increments agree with "
            "the simulation the log was made from to the 13 digits the log keeps (tested).", "", _END]
    return "\n".join(out)
