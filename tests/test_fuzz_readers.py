"""Property-based fuzzing (hypothesis) of every reader of user files.

Each example starts from a valid file (a shipped preset, or one written by the project's
own writer), mutates it (values replaced by numbers, NaN, infinities, quantities with
random units, strings, lists, tables; keys deleted, misspelt or added; bytes flipped,
the file cut short) and reads it. The reader must end in a clean result or an
:class:`rins_cal.config.InputError` (which the command line turns into a message and exit
status 2); anything else (a traceback) fails the test with the offending file.

Adding a reader is one line in :data:`READERS`: a name, the function that reads a path,
and the kind of file (``toml``, ``json`` or ``npz``) with the valid seed files.

The default suite runs a bounded number of examples per reader (a few seconds in all);
``pytest -m slow tests/test_fuzz_readers.py`` runs many more.
"""
from __future__ import annotations

import datetime as dt
import json
import math
import os
import tomllib
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import HealthCheck, given, settings, strategies as st  # noqa: E402

from rins_cal import units  # noqa: E402
from rins_cal.config import InputError  # noqa: E402

FAST_EXAMPLES = int(os.environ.get("RINS_CAL_FUZZ_EXAMPLES", "25"))
SLOW_EXAMPLES = 1500
#: examples each reader ran in this session (printed at the end with -s)
COUNTS: dict[str, int] = {}


# ------------------------------------------------------------------ TOML, written back
def _toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, (dt.date, dt.datetime)):
        return v.isoformat()
    if isinstance(v, str):
        return json.dumps(v)  # a TOML basic string is a JSON string for the characters drawn here
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(type(v))


def toml_text(doc: dict) -> str:
    """A TOML document for the dict (top-level scalars first, then one [table] per dict)."""
    lines = [f"{json.dumps(str(k))} = {_toml_value(v)}" for k, v in doc.items() if not isinstance(v, dict)]
    for k, v in doc.items():
        if isinstance(v, dict):
            lines.append(f"[{json.dumps(str(k))}]")
            lines += [f"{json.dumps(str(kk))} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


_UNITS = sorted(units.UNITS) + ["deg/hr", "Nm", "", "furlong", "deg /h"]
_numbers = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**20, 10**20),
                     st.sampled_from([0.0, -0.0, 1e-300, 1e308, -180.0, 90.0, 1e9]))
_quantity = st.builds(lambda x, u, sp: f"{x}{sp}{u}", _numbers, st.sampled_from(_UNITS), st.sampled_from([" ", "", "  "]))
_short_text = st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=12)
_scalars = st.one_of(_quantity, _numbers, st.booleans(), _short_text,
                     st.sampled_from(["U +180", "E -90", "N +nan", "U +inf", "-E -N U", "stop", "turn", "A",
                                      "jo2023-16", "none", "normal", "fixed"]),
                     st.dates(min_value=dt.date(1, 1, 1), max_value=dt.date(9999, 12, 31)))
_values = st.recursive(_scalars, lambda inner: st.one_of(st.lists(inner, max_size=4),
                                                         st.dictionaries(_short_text, inner, max_size=3)),
                       max_leaves=8)


def _paths(doc, prefix=()):
    """Every (container, key) in a parsed document."""
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield prefix + (k,)
            yield from _paths(v, prefix + (k,))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield prefix + (i,)
            yield from _paths(v, prefix + (i,))


def _get(doc, path):
    for p in path:
        doc = doc[p]
    return doc


@st.composite
def mutated_tree(draw, base: dict) -> dict:
    """``base`` with one to four random edits: replace a value, delete a key, add a key
    (a near-miss of an existing one or random text), or empty a table."""
    doc = _copy(base)
    for _ in range(draw(st.integers(1, 4))):
        paths = list(_paths(doc))
        op = draw(st.sampled_from(["replace", "replace", "replace", "delete", "add", "typo"]))
        if not paths:
            op = "add"
        if op == "add":
            holders = [()] + [p for p in paths if isinstance(_get(doc, p), dict)]
            h = _get(doc, draw(st.sampled_from(holders)))
            h[draw(_short_text)] = draw(_values)
            continue
        path = draw(st.sampled_from(paths))
        parent, key = _get(doc, path[:-1]), path[-1]
        if op == "replace":
            parent[key] = draw(_values)
        elif op == "delete":
            del parent[key]
        elif op == "typo" and isinstance(key, str) and key:
            i = draw(st.integers(0, len(key) - 1))
            parent[key[:i] + key[i + 1:] + key[i]] = parent.pop(key)
    return doc


def _copy(obj):
    if isinstance(obj, dict):
        return {k: _copy(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return [_copy(v) for v in obj]
    return obj


def _preset_files(package: str) -> list[Path]:
    return sorted(Path(str(p)) for p in resources.files(package).iterdir() if p.name.endswith(".toml"))


@st.composite
def toml_files(draw, seeds: list[Path]) -> bytes:
    seed = draw(st.sampled_from(seeds))
    if draw(st.integers(0, 9)) == 0:  # raw damage to the text: cut short, or a byte replaced
        raw = seed.read_bytes()
        i = draw(st.integers(0, len(raw)))
        return raw[:i] if draw(st.booleans()) else raw[:i] + bytes([draw(st.integers(0, 255))]) + raw[i + 1:]
    with open(seed, "rb") as fh:
        base = tomllib.load(fh)
    return toml_text(draw(mutated_tree(base))).encode("utf-8")


# ------------------------------------------------------------------ JSON and npz
@st.composite
def json_files(draw, seeds: list[Path]) -> bytes:
    seed = draw(st.sampled_from(seeds))
    if draw(st.integers(0, 9)) == 0:
        raw = seed.read_bytes()
        return raw[:draw(st.integers(0, len(raw)))]
    base = json.loads(seed.read_text())
    doc = draw(mutated_tree(base))
    return json.dumps(doc, default=str).encode("utf-8")  # NaN / Infinity are written as JSON allows them


_DTYPES = [np.float64, np.float32, np.int8, np.int16, np.int64, np.bool_, np.complex128]


@st.composite
def npz_files(draw, seeds: list[Path]) -> bytes:
    """A valid ``.npz`` with members dropped, replaced (other shape, dtype, NaN), its JSON
    ``meta`` mutated, or its bytes damaged."""
    import io
    import zipfile

    seed = draw(st.sampled_from(seeds))
    raw = seed.read_bytes()
    kind = draw(st.sampled_from(["members", "members", "meta", "meta", "bytes"]))
    if kind == "bytes":
        i = draw(st.integers(0, len(raw) - 1))
        if draw(st.booleans()):
            return raw[:i]
        return raw[:i] + bytes([raw[i] ^ draw(st.integers(1, 255))]) + raw[i + 1:]
    with np.load(io.BytesIO(raw), allow_pickle=False) as z:
        members = {k: z[k] for k in z.files}
    if kind == "meta" and "meta" in members:
        meta = json.loads(str(members["meta"]))
        members["meta"] = np.array(json.dumps(draw(mutated_tree(meta)), default=str))
    else:
        for _ in range(draw(st.integers(1, 3))):
            name = draw(st.sampled_from(sorted(members)))
            op = draw(st.sampled_from(["drop", "dtype", "shape", "nan", "scalar"]))
            a = members[name]
            if op == "drop":
                del members[name]
            elif op == "dtype" and a.dtype.kind in "biufc":
                members[name] = a.astype(draw(st.sampled_from(_DTYPES)))
            elif op == "shape":
                members[name] = a.reshape(-1)[: draw(st.integers(0, max(0, a.size)))]
            elif op == "nan" and a.dtype.kind == "f" and a.size:
                b = a.copy()
                b.flat[draw(st.integers(0, a.size - 1))] = draw(st.sampled_from([np.nan, np.inf, -np.inf, 1e300]))
                members[name] = b
            elif op == "scalar":
                members[name] = np.array(draw(st.sampled_from([0, 1.5, "x"])))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for k, v in members.items():
            with zf.open(k + ".npy", "w") as fh:
                np.lib.format.write_array(fh, np.asanyarray(v), allow_pickle=False)
    return buf.getvalue()


# ------------------------------------------------------------------ seed files made by the project's writers
#: the folder of the seed files (under pytest's own temporary folder, set by :func:`_seed_folder`)
_SEEDS = Path()


@pytest.fixture(scope="module", autouse=True)
def _seed_folder(tmp_path_factory):
    global _SEEDS
    _SEEDS = tmp_path_factory.mktemp("fuzz-seeds")


def _dataset_seed() -> list[Path]:
    from rins_cal.dataset import write_dataset
    from rins_cal.scenario import load_scenario
    from rins_cal.simulate import ImuData

    p = _SEEDS / "small.npz"
    if not p.exists():
        n = 40
        rng = np.random.default_rng(1)
        sc = load_scenario("jo2023")
        meta = {"site": {"lat": sc.site.lat, "lon": sc.site.lon, "alt": sc.site.alt}, "date": "2023-01-01",
                "scheme": {"name": sc.scheme.name}, "seed": 1, "run": 0}
        data = ImuData(rng.normal(0, 1e-4, (n, 3)), rng.normal(0, 1e-2, (n, 3)),
                       np.tile([1.0, 0.0, 0.0, 0.0], (n, 1)), np.zeros(n, np.int8), np.zeros(n, np.int16),
                       10.0, meta)
        write_dataset(p, data)
    return [p]


def _read_dataset(path):
    from rins_cal.dataset import read_dataset
    return read_dataset(path)


#: the session's calibration file (the ``shipped_calibration`` fixture), set by the test
_SHIPPED_CALIBRATION: list[Path] = []


def _calibration_seed() -> list[Path]:
    p = _SEEDS / "calibration.json"
    if not p.exists():
        if _SHIPPED_CALIBRATION:        # the fit of the shipped dataset the session made once
            p.write_bytes(_SHIPPED_CALIBRATION[0].read_bytes())
        else:
            from rins_cal.cli import main
            ds = Path(__file__).resolve().parents[1] / "datasets" / "cal-dwell-zyy-coil-1hz.npz"
            assert main(["fit", str(ds), "-o", str(p)]) == 0
    return [p]


def _read_calibration(path):
    from rins_cal.fit.calibration import load_calibration
    cal = load_calibration(path)
    from rins_cal.budget import load_param_cov
    from rins_cal.scenario import load_scenario
    from rins_cal.sensors import prior_covariance
    load_param_cov(path, prior_covariance(load_scenario("jo2023").errors))  # as `budget --calibration` reads it
    return cal


def _cache_case():
    from rins_cal.budget import budget_cases
    from rins_cal.scenario import load_scenario
    return budget_cases(load_scenario("jo2023"), ["gyro_bias"])[0]


def _cache_seed() -> list[Path]:
    from rins_cal.budget import ResultCache

    cache = ResultCache(_SEEDS / "cache")
    case = _cache_case()
    p = cache.path(case, "k" * 24)
    if not p.exists():
        m, runs = 11, 5
        t = np.linspace(0, 3600.0, m)
        arrays = {k: np.abs(np.random.default_rng(2).normal(100, 10, m)) for k in
                  ("mean_n", "mean_e", "std_n", "std_e", "rms_h", "sigma_n", "sigma_e")}
        arrays.update(t=t, trms_cov=np.array(120.0), run_trms=np.full(runs, 110.0), elapsed=np.array(0.1))
        cache.save(case, "k" * 24, arrays)
    return [p]


def _read_cache_row(path):
    """What ``budget --resume`` does with a cache file: load it under its key and make the row."""
    import shutil
    from rins_cal.budget import ResultCache, _row_from_arrays

    cache = ResultCache(Path(path).parent / "cache-under-test")
    case = _cache_case()
    dest = cache.path(case, "k" * 24)
    dest.parent.mkdir(exist_ok=True)
    shutil.copyfile(path, dest)
    d = cache.load(case, "k" * 24)
    return None if d is None else _row_from_arrays(case, d, 5, 1, cached=True)


def _reader(module: str, name: str):
    def read(path):
        import importlib
        return getattr(importlib.import_module(module), name)(path)
    return read


#: name -> (read(path), file kind, seed files); one line a reader
READERS = {
    "scheme": (_reader("rins_cal.scheme", "load_scheme"), "toml", lambda: _preset_files("rins_cal.presets.schemes")),
    "scenario": (_reader("rins_cal.scenario", "load_scenario"), "toml",
                 lambda: _preset_files("rins_cal.presets.scenarios")),
    "procedure": (_reader("rins_cal.procedure", "load_procedure"), "toml",
                  lambda: _preset_files("rins_cal.presets.procedures")),
    "dataset": (_read_dataset, "npz", _dataset_seed),
    "calibration": (_read_calibration, "json", _calibration_seed),
    "budget-cache": (_read_cache_row, "npz", _cache_seed),
    "mapping": (_reader("rins_cal.logio", "load_mapping"), "toml", lambda: [ROOT / "datasets" / "example-mapping.toml"]),
    "motion": (_reader("rins_cal.moored", "load_motion"), "toml", lambda: _preset_files("rins_cal.presets.motions")),
}
#: the module each reader needs (a reader whose module is not in this tree yet is skipped)
_NEEDS = {"mapping": "rins_cal.logio", "motion": "rins_cal.moored"}
ROOT = Path(__file__).resolve().parents[1]
_STRATEGY = {"toml": toml_files, "json": json_files, "npz": npz_files}
_SUFFIX = {"toml": ".toml", "json": ".json", "npz": ".npz"}


def _available(name: str) -> bool:
    import importlib.util
    return name not in _NEEDS or importlib.util.find_spec(_NEEDS[name]) is not None


def _fuzz(name: str, examples: int, work: Path) -> None:
    """``examples`` mutated files for reader ``name``, written in ``work`` (a failing one is kept there)."""
    if not _available(name):
        pytest.skip(f"the {name} reader ({_NEEDS[name]}) is not in this tree")
    read, kind, seeds = READERS[name]
    seed_files = seeds()
    path = work / f"input{_SUFFIX[kind]}"

    @settings(max_examples=examples, deadline=None, database=None, derandomize=examples <= FAST_EXAMPLES,
              suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
    @given(_STRATEGY[kind](seed_files))
    def check(content: bytes):
        COUNTS[name] = COUNTS.get(name, 0) + 1
        path.write_bytes(content)
        try:
            read(path)
        except InputError as exc:
            assert str(exc).strip(), "an InputError needs a message"
        except Exception as exc:  # a traceback for the user: show the input that caused it
            keep = work / f"failing{_SUFFIX[kind]}"
            keep.write_bytes(content)
            raise AssertionError(f"{name} reader raised {type(exc).__name__}: {exc} (input kept in {keep})") from exc

    check()


@pytest.mark.parametrize("name", sorted(READERS))
def test_reader_fuzz(name, request, tmp_path):
    if name == "calibration" and not _SHIPPED_CALIBRATION:
        _SHIPPED_CALIBRATION.append(request.getfixturevalue("shipped_calibration"))
    _fuzz(name, FAST_EXAMPLES, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(READERS))
def test_reader_fuzz_long(name, request, tmp_path):
    if name == "calibration" and not _SHIPPED_CALIBRATION:
        _SHIPPED_CALIBRATION.append(request.getfixturevalue("shipped_calibration"))
    _fuzz(name, SLOW_EXAMPLES, tmp_path)


def test_seed_files_are_valid():
    """The fuzzing starts from files every reader accepts (else it tests nothing)."""
    for name, (read, _kind, seeds) in READERS.items():
        if not _available(name):
            continue
        for p in seeds():
            read(p)


def test_toml_writer_round_trips():
    for p in _preset_files("rins_cal.presets.scenarios") + _preset_files("rins_cal.presets.schemes"):
        with open(p, "rb") as fh:
            doc = tomllib.load(fh)
        assert tomllib.loads(toml_text(doc)) == doc


# ------------------------------------------------------------- what the long fuzz found
# Each input below made a reader raise something other than InputError (a traceback for the
# user) until the reader checked it; `pytest -m slow` found them. Through the commands: exit 2,
# the file and key named, no traceback.

def _rezip(src: Path, dst: Path, edit) -> None:
    """``src`` copied to ``dst`` with member ``name``'s bytes replaced by ``edit(name, data)``."""
    import zipfile
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w") as zo:
        for info in zi.infolist():
            zo.writestr(info.filename, edit(info.filename, zi.read(info.filename)))


def test_a_member_with_a_garbled_npy_header_is_a_damaged_dataset(tmp_path, capsys):
    # numpy parses the .npy header with ast.literal_eval: a garbled one is a SyntaxError or
    # (an unclosed bracket) a tokenize.TokenError, neither of them a ValueError
    from rins_cal.cli import main
    from rins_cal.dataset import DatasetError, read_dataset
    src = _dataset_seed()[0]
    for bad in (b"'shape': )", b"'shape': (("):
        p = tmp_path / "bad.npz"
        _rezip(src, p, lambda n, d: d.replace(b"'shape': (", bad, 1) if n == "dtheta.npy" else d)
        with pytest.raises(DatasetError, match="corrupt"):
            read_dataset(p)
        assert main(["navigate", str(p), "-o", str(tmp_path / "e.csv"), "--force"]) == 2
        err = capsys.readouterr().err
        assert "bad.npz" in err and "Traceback" not in err


def test_a_mapping_quantity_that_is_not_a_string_names_the_key(tmp_path, capsys):
    from rins_cal.cli import main
    text = (ROOT / "datasets" / "example-mapping.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace('quantity = "rate"', "quantity = []", 1))
    assert main(["import", str(ROOT / "datasets" / "example-log.csv"), "--mapping", str(bad),
                 "-o", str(tmp_path / "log.npz")]) == 2
    err = capsys.readouterr().err
    assert "gyro.quantity" in err and "Traceback" not in err


def test_a_calibration_whose_basis_is_degenerate_is_refused(shipped_calibration, tmp_path, capsys):
    # a zeroed direction made residual_covariance's completion to a basis non-square (LinAlgError)
    from rins_cal.cli import main
    doc = json.loads(Path(shipped_calibration).read_text())
    doc["basis"]["estimated"][0] = [0.0] * len(doc["basis"]["estimated"][0])
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(doc))
    assert main(["budget", "--calibration", str(bad), "--scheduler", "sync", "--runs", "2"]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "basis" in err and "Traceback" not in err


def test_a_damaged_design_cache_file_is_computed_again(tmp_path, monkeypatch):
    from rins_cal.fit import design as D
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.setattr(D, "_MOMENTS", {})
    first = D.mission_moments(hours=1.0)
    (f,) = (tmp_path / "rins-cal" / "design").glob("moments-*.npz")
    for damage in (b"not a zip", f.read_bytes()[:100]):
        f.write_bytes(damage)
        D._MOMENTS.clear()
        again = D.mission_moments(hours=1.0)
        assert np.array_equal(again.M, first.M) and np.array_equal(again.M_ell, first.M_ell)
        assert D._cached_moments(f, "x", 1.0) is not None       # and the file was written again


def _patch_header(src: Path, dst: Path, member: bytes, field: str, value: int) -> None:
    """``src`` with ``member``'s general-purpose flags (``field="flags"``) or compression method
    (``"method"``) set to ``value`` in its local and central headers (what an encrypting
    writer, one with an exotic method, or a damaged byte leaves)."""
    import struct
    b = bytearray(src.read_bytes())
    offsets = {"flags": (6, 8), "method": (8, 10)}[field]
    for sig, off, off_name, name_len_at in ((b"PK\x03\x04", offsets[0], 30, 26), (b"PK\x01\x02", offsets[1], 46, 28)):
        i = 0
        while (i := b.find(sig, i)) >= 0:
            n = struct.unpack_from("<H", b, i + name_len_at)[0]
            if bytes(b[i + off_name:i + off_name + n]) == member:
                struct.pack_into("<H", b, i + off, value)
            i += 4
    dst.write_bytes(bytes(b))


def test_an_encrypted_or_exotically_compressed_member_is_named(tmp_path, capsys):
    # zipfile raises RuntimeError (encrypted) and NotImplementedError (an unknown method)
    from rins_cal.cli import main
    from rins_cal.dataset import DatasetError, read_dataset
    src = _dataset_seed()[0]
    enc = tmp_path / "encrypted.npz"
    _patch_header(src, enc, b"q_ns.npy", "flags", 0x1)
    odd = tmp_path / "method.npz"
    _patch_header(src, odd, b"dtheta.npy", "method", 99)
    for p, words in ((enc, "q_ns.npy is encrypted"), (odd, "compression method 99")):
        with pytest.raises(DatasetError, match=words):
            read_dataset(p)
        assert main(["navigate", str(p), "-o", str(tmp_path / "e.csv"), "--force"]) == 2
        err = capsys.readouterr().err
        assert p.name in err and "Traceback" not in err
