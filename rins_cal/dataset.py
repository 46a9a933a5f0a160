"""The rins-cal dataset file: IMU increments, optional channels, and the truth where known.

Format version 2 is an **uncompressed** NumPy ``.npz`` (``np.savez``): a zip archive with
one ``.npy`` file per member, readable by any NumPy, writable by a third party with
numpy and json alone. The complete schema (every member and meta key, required or
optional, type, unit, frame) is one JSON Schema file shipped in the package,
``rins_cal/schemas/dataset.schema.json``; the meta document is checked against it on
reading, and ``docs/file-formats.md`` is rendered from it (``python -m rins_cal.dataset
docs/file-formats.md``). Version 1 files (``q_ns``, ``label``, ``turn`` required) still read.
A meta document the schema passed is remembered by content (SHA-256 of the schema file and
of the document checked, in ``$XDG_CACHE_HOME/rins-cal/passed-meta.txt``, the last 512): a
later read of the same document skips jsonschema, whose import is some 0.2 s of a fresh
command; a document that fails is never remembered, and the checks jsonschema does not make
(every row of the long arrays, NaN and infinity, the segment table's times) run every time.

Why npz and not HDF5: the stored (uncompressed) members of a zip are contiguous byte
ranges of the file, so a member can be **memory-mapped** in place (``mmap=True``): a
100 h, 100 Hz record (36 M samples, 3.2 GB) is never held in memory at once, a command
touches only the members it needs, and the version 1 files and the shipped dataset stay
the same format. Integrity comes from the zip's CRC-32 of every member, checked in the
same pass as the read: by :mod:`zipfile` for a full read, by :func:`iter_chunks` (1 GB/s,
``zlib.crc32`` over the chunks as they stream) for a memory-mapped one. The content id of
a file (:func:`content_id`) is a BLAKE2b hash of the meta document and the members'
names, sizes and CRCs from the zip directory: it costs no pass over the data and is as
strong as the CRCs that the read verifies. (HDF5 would give chunked storage with a
Fletcher-32 filter too, at the price of a library for every writer and a second format.)

float64 keeps the increments exact: a 0.01 deg/h bias adds 5e-10 rad to a 100 Hz
increment, far above float64's resolution and far below float32's.
"""
from __future__ import annotations

import functools
import hashlib
import json
import math
import struct
import sys
import tokenize
import zipfile
import zlib
from importlib import resources
from pathlib import Path

import numpy as np

from .config import InputError
from .caches import cache_dir
from .outputs import atomic_write, check_outputs
from .imudata import ImuData

#: what numpy and zipfile raise on a damaged archive or member header (numpy parses the .npy
#: header with ``ast.literal_eval``, so a corrupt header is a SyntaxError or a tokenize.TokenError)
_DAMAGED = (zipfile.BadZipFile, EOFError, OSError, ValueError, SyntaxError, tokenize.TokenError)


def _compressions() -> frozenset:
    """The zip compression methods this Python reads (stored and deflated always; bzip2 and
    LZMA where their modules are built in)."""
    out = {zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED}
    for name, mod in (("ZIP_BZIP2", "bz2"), ("ZIP_LZMA", "lzma")):
        try:
            __import__(mod)
            out.add(getattr(zipfile, name))
        except ImportError:  # pragma: no cover - a Python built without them
            pass
    return frozenset(out)


_COMPRESSIONS = _compressions()

__all__ = ["FORMAT", "VERSION", "write_dataset", "read_dataset", "iter_chunks", "check_ahead", "content_id", "DatasetError",
           "load_schema", "validate_meta", "render_schema_markdown"]

FORMAT = "rins-cal dataset"
VERSION = 2
#: member -> (dtype, width; 0 for one column)
_ARRAYS = {"dtheta": (np.float64, 3), "dv": (np.float64, 3), "q_ns": (np.float64, 4), "label": (np.int8, 0),
           "turn": (np.int16, 0), "t_stamp": (np.float64, 0), "encoder": (np.float64, 2),
           "temperature": (np.float64, 0)}
_FIELDS = ("dtheta", "dv", "q_ns", "label", "turn", "t_stamp", "encoder", "temperature")
UNITS = {"dtheta": "rad", "dv": "m/s", "q_ns": "1", "t_stamp": "s", "encoder": "rad", "temperature": "K",
         "rate_hz": "Hz", "time": "s", "site.lat": "rad", "site.lon": "rad", "site.alt": "m", "truth.field_n": "T",
         "errors": "SI (rad/s, m/s^2, rad/s/T)"}
FRAMES = {"n": "ENU local level", "b": "vehicle (gimbal base)", "s": "IMU", "q_ns": "s to n, scalar first",
          "dtheta": "s", "dv": "s", "encoder": "gimbal (outer, inner)"}
_DOC = "docs/file-formats.md (the dataset schema)"


class DatasetError(InputError):
    """A dataset file that cannot be read as it stands."""


# ----------------------------------------------------------------------------- schema

@functools.lru_cache(maxsize=1)
def load_schema() -> dict:
    """The JSON Schema of the dataset (the meta document; ``x-members`` the arrays)."""
    text = resources.files("rins_cal").joinpath("schemas/dataset.schema.json").read_text(encoding="utf-8")
    return json.loads(text)


@functools.lru_cache(maxsize=1)
def _validator():
    import jsonschema

    return jsonschema.Draft202012Validator(load_schema())


# ----------------------------------------------------------------------------- validated before

#: meta documents the schema has passed, by content: a fresh command that reads a file read
#: before need not import jsonschema (some 0.2 s of a command's start-up)
_PASSED_NAME = "passed-meta.txt"
#: entries kept (the most recent): one line of 64 hex digits each
_PASSED_KEEP = 512


def _passed_path() -> Path:
    return cache_dir() / _PASSED_NAME


@functools.lru_cache(maxsize=1)
def _schema_digest() -> bytes:
    text = resources.files("rins_cal").joinpath("schemas/dataset.schema.json").read_bytes()
    return hashlib.sha256(text).digest()


def _passed_key(sampled: dict) -> str | None:
    """SHA-256 of the schema file and the document jsonschema checks (canonical JSON): the
    same key means the same check with the same answer. None where the document has no
    canonical JSON (a value json cannot write: the schema check then runs)."""
    try:
        text = json.dumps(sampled, sort_keys=True, separators=(",", ":"), allow_nan=False)
    except (TypeError, ValueError):
        return None
    return hashlib.sha256(_schema_digest() + text.encode()).hexdigest()


def _passed_before(key: str) -> bool:
    try:
        return key in _passed_path().read_text().split()
    except (OSError, ValueError):
        return False


def _note_passed(key: str) -> None:
    """Remember a document the schema passed; a cache that cannot be written is skipped."""
    from .outputs import atomic_write_text

    path = _passed_path()
    try:
        try:
            keys = [k for k in path.read_text().split() if len(k) == 64 and k != key]
        except (OSError, ValueError):
            keys = []
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, "\n".join(keys[-(_PASSED_KEEP - 1):] + [key]) + "\n")
    except OSError:
        pass


def _schema_node(path) -> dict:
    node = load_schema()
    for p in path:
        if isinstance(p, int):
            node = node.get("items", {})
        else:
            node = node.get("properties", {}).get(p, {})
    return node


def validate_meta(meta, source=None) -> None:
    """Check a meta document against the schema and for non-finite numbers; the first
    problem becomes a :class:`DatasetError` naming the key and the fix."""
    if not isinstance(meta, dict):
        raise DatasetError(f"the meta member is not a JSON object (got {type(meta).__name__})", source=source,
                           key="meta", fix=f"write meta as np.array(json.dumps({{...}})); see {_DOC}")
    sampled = _sampled(meta)
    key = _passed_key(sampled)
    if key is not None and _passed_before(key):
        errors = []             # this very document passed this very schema before (_passed_key)
    else:
        errors = sorted(_validator().iter_errors(sampled),
                        key=lambda e: (len(e.absolute_path), list(map(str, e.path))))
        if not errors and key is not None:
            _note_passed(key)
    if not errors:
        errors = _array_errors(meta)
    if errors:
        e = errors[0]
        path = list(e.absolute_path)
        where = ".".join(["meta"] + [str(p) for p in path])
        if e.validator == "required":
            missing = [k for k in e.validator_value if isinstance(e.instance, dict) and k not in e.instance][0]
            node = _schema_node(path + [missing])
            unit = f" ({node['x-unit']})" if "x-unit" in node else ""
            raise DatasetError(f"required meta key '{missing}' is missing", source=source, key=f"{where}.{missing}",
                               fix=f"add '{missing}': {node.get('description', '')}{unit}; see {_DOC}")
        node = _schema_node(path)
        unit = f" ({node['x-unit']})" if "x-unit" in node else ""
        raise DatasetError(f"meta value {e.instance!r:.80} is invalid: {e.message:.200}", source=source, key=where,
                           fix=f"{where} is {node.get('description', 'described in the schema')}{unit}; see {_DOC}")
    bad = _first_nonfinite(meta, "meta")
    if bad:
        raise DatasetError("the meta document holds a NaN or infinite number", source=source, key=bad,
                           fix="write finite numbers only (JSON has no NaN; Python's json writes one unless "
                               "allow_nan=False)")
    seg = meta.get("segments")
    if seg:
        m = len(seg["t0"])
        for k, v in seg.items():
            if isinstance(v, list) and len(v) != m:
                raise DatasetError(f"segment table column '{k}' has {len(v)} entries, 't0' has {m}", source=source,
                                   key=f"meta.segments.{k}", fix="give every segment column one entry per segment")
        t0 = np.asarray(seg["t0"], float)
        dur = np.asarray(seg["duration"], float)
        if m and (np.any(np.abs(t0[1:] - (t0[:-1] + dur[:-1])) > 1e-6 * np.maximum(1.0, np.abs(t0[1:])))):
            i = int(np.flatnonzero(np.abs(t0[1:] - (t0[:-1] + dur[:-1])) > 1e-6 * np.maximum(1.0, np.abs(t0[1:])))[0])
            raise DatasetError(f"segment {i + 1} starts at {t0[i + 1]} s, segment {i} ends at {t0[i] + dur[i]} s",
                               source=source, key="meta.segments.t0",
                               fix="segments are in time order and contiguous: t0[i+1] = t0[i] + duration[i]")


class _ArrayError:
    """A schema violation found by the vectorised check of a long array (same fields as
    the jsonschema errors used above)."""

    def __init__(self, path, instance, message):
        self.absolute_path = path
        self.path = path
        self.instance = instance
        self.message = message
        self.validator = "items"


_SAMPLE = 16          # longer than any minItems of the schema


def _sampled(meta: dict) -> dict:
    """``meta`` with every long list cut to its first ``_SAMPLE`` entries: jsonschema checks one
    item at a time in Python (some 0.5 ms each), so the long columns of a segment table
    (thousands of segments in a 100 h scheme record) are checked by :func:`_array_errors`."""
    def cut(obj):
        if isinstance(obj, dict):
            return {k: cut(v) for k, v in obj.items()}
        if isinstance(obj, list) and len(obj) > _SAMPLE:
            return [cut(v) for v in obj[:_SAMPLE]]
        return obj
    return cut(meta)


def _item_spec(node):
    """(trailing shape, kind, minimum) of an array-of-numbers schema node, or None."""
    shape = []
    while node.get("type") == "array" and "items" in node:
        sub = node["items"]
        if sub.get("type") == "array":
            if sub.get("minItems") is None or sub.get("minItems") != sub.get("maxItems"):
                return None
            shape.append(sub["minItems"])
        node = sub
    kind = "enum" if "enum" in node else node.get("type")
    if kind not in ("number", "integer", "enum"):
        return None
    return tuple(shape), kind, node


def _array_errors(meta: dict) -> list:
    """The schema's item rules applied with numpy to every long array of ``meta``."""
    out = []

    def walk(obj, schema, path):
        if isinstance(obj, dict):
            for k, v in obj.items():
                sub = schema.get("properties", {}).get(k)
                if sub is not None:
                    walk(v, sub, path + [k])
            return
        if not (isinstance(obj, list) and len(obj) > _SAMPLE):
            return
        spec = _item_spec(schema)
        if spec is None:
            return
        shape, kind, node = spec
        try:
            a = np.asarray(obj, dtype=float)
        except (ValueError, TypeError):
            out.append(_ArrayError(path, obj[:3], f"the entries are not all numbers of shape {shape or 'scalar'}"))
            return
        if a.shape[1:] != shape:
            out.append(_ArrayError(path, obj[:3], f"each entry must have shape {list(shape) or 'scalar'}, "
                                                  f"got {list(a.shape[1:])}"))
            return
        bad = np.zeros(len(a), bool)
        flat = a.reshape(len(a), -1)
        if kind == "enum":
            bad |= ~np.isin(flat, node["enum"]).all(axis=1)
        if kind == "integer":
            bad |= (flat != np.round(flat)).any(axis=1)
        if "minimum" in node:
            bad |= (flat < node["minimum"]).any(axis=1)
        if bad.any():
            i = int(np.flatnonzero(bad)[0])
            out.append(_ArrayError(path + [i], obj[i], f"entry {i} breaks the rule {_type_text(node)}"
                                   + (f" >= {node['minimum']}" if "minimum" in node else "")))

    walk(meta, load_schema(), [])
    return out


def _first_nonfinite(obj, where):
    if isinstance(obj, list) and len(obj) > 8:
        try:
            a = np.asarray(obj, dtype=float)
        except (ValueError, TypeError):
            a = None
        if a is not None:
            if np.isfinite(a).all():
                return None
            idx = np.argwhere(~np.isfinite(a))[0]
            return where + "".join(f"[{int(i)}]" for i in idx)
    if isinstance(obj, float):
        return None if math.isfinite(obj) else where
    if isinstance(obj, dict):
        for k, v in obj.items():
            r = _first_nonfinite(v, f"{where}.{k}")
            if r:
                return r
    elif isinstance(obj, list):
        for i, v in enumerate(obj):
            r = _first_nonfinite(v, f"{where}[{i}]")
            if r:
                return r
    return None


# ----------------------------------------------------------------------------- writing

def _meta_for(data: ImuData) -> dict:
    meta = dict(data.meta)
    meta.update({"format": FORMAT, "version": VERSION, "n_samples": data.n, "rate_hz": float(data.rate_hz),
                 "units": UNITS, "frames": FRAMES})
    meta.setdefault("duration", data.n / float(data.rate_hz))
    return meta


def write_dataset(path: str | Path, data: ImuData, *, overwrite: bool = False) -> Path:
    """Write ``data`` to ``path`` (``.npz`` added if missing) in format version 2; the
    members that are ``None`` (no truth, no time stamps, ...) are left out. The meta
    document is checked against the schema first, so an invalid file is never written.
    Refuses to replace an existing file unless ``overwrite``; writes to a temporary file
    first so an interrupted write leaves no partial file under the final name."""
    path = Path(path)
    if path.suffix != ".npz":
        path = path.with_suffix(path.suffix + ".npz") if path.suffix else path.with_suffix(".npz")
    check_outputs([path], overwrite)
    meta = _meta_for(data)
    validate_meta(meta, source=path)
    arrays = {}
    for k in _FIELDS:
        a = getattr(data, k)
        if a is None:
            continue
        dtype, width = _ARRAYS[k]
        arrays[k] = np.ascontiguousarray(a, dtype=dtype)
        shape = (data.n, width) if width else (data.n,)
        if arrays[k].shape != shape:
            raise DatasetError(f"member {k!r} has shape {arrays[k].shape}, expected {shape}", source=path)
    return atomic_write(path, lambda fh: np.savez(fh, **arrays, meta=np.array(json.dumps(meta, allow_nan=False))))


# ----------------------------------------------------------------------------- reading

class _Member:
    """Where a stored ``.npy`` member lies in the file."""

    __slots__ = ("name", "crc", "size", "stored", "data_start", "array_offset", "dtype", "shape", "fortran")

    def __init__(self, name, info: zipfile.ZipInfo):
        self.name = name
        self.crc = info.CRC
        self.size = info.file_size
        self.stored = info.compress_type == zipfile.ZIP_STORED
        self.data_start = self.array_offset = None
        self.dtype = self.shape = self.fortran = None


def _scan(path: Path, fh) -> dict[str, _Member]:
    """The members of the archive and, for stored ones, their array headers (a few
    hundred bytes read per member)."""
    members = {}
    with zipfile.ZipFile(fh) as zf:
        infos = zf.infolist()
    for info in infos:
        if not info.filename.endswith(".npy"):
            continue
        if info.flag_bits & 0x1:
            raise DatasetError(f"member {info.filename} is encrypted", source=path, key=info.filename[:-4],
                               fix="write the archive without a password (numpy.savez or savez_compressed)")
        if info.compress_type not in _COMPRESSIONS:
            raise DatasetError(f"member {info.filename} uses zip compression method {info.compress_type}, which "
                               "this Python cannot read", source=path, key=info.filename[:-4],
                               fix="write it stored or deflated (numpy.savez or savez_compressed)")
        m = _Member(info.filename[:-4], info)
        members[m.name] = m
        if not m.stored:
            continue
        fh.seek(info.header_offset)
        hdr = fh.read(30)
        if len(hdr) < 30 or hdr[:4] != b"PK\x03\x04":
            raise zipfile.BadZipFile(f"bad local header of member {info.filename}")
        n_name, n_extra = struct.unpack("<HH", hdr[26:30])
        m.data_start = info.header_offset + 30 + n_name + n_extra
        fh.seek(m.data_start)
        version = np.lib.format.read_magic(fh)
        if version == (1, 0):
            m.shape, m.fortran, m.dtype = np.lib.format.read_array_header_1_0(fh)
        elif version == (2, 0):
            m.shape, m.fortran, m.dtype = np.lib.format.read_array_header_2_0(fh)
        else:  # pragma: no cover - numpy writes 1.0 (or 2.0 for huge headers)
            m.stored = False
            continue
        m.array_offset = fh.tell()
    return members


def read_dataset(path: str | Path, *, members=None, mmap: bool = False, verify: bool = False,
                 alongside=None) -> ImuData:
    """Read a dataset file (version 1 or 2), verifying format, version, the meta
    document against the schema, shapes and (for what is read) the checksums.

    ``members``: the array members to read (default all present; ``dtheta`` and ``dv``
    always); the others are ``None``. ``mmap``: memory-map the stored members instead of
    reading them (nothing is read until it is used; their CRC is verified by
    :func:`iter_chunks` as they stream, and the finiteness of the increments there too).
    ``mmap`` with ``verify``: the mapped members are CRC-checked and checked for NaN/inf
    now, in one pass over the mapping (that pass is the read: the pages stay mapped for
    what follows; no copy of the data and no new memory, which a fresh process pays for
    page by page). Without ``mmap`` every member read is CRC-checked in the read itself,
    by zipfile. ``alongside`` (with ``mmap`` and ``verify``): a call made in this process
    while a forked one runs that pass, when the mapped members are large (``rins-cal fit``
    imports GTSAM meanwhile); the dataset is returned verified either way."""
    path = Path(path)
    if path.is_dir():
        raise DatasetError("is a directory, not a dataset file", source=path,
                           fix="give the .npz file itself (rins-cal simulate or rins-cal import writes one)")
    if not path.is_file():
        raise DatasetError("dataset file not found", source=path,
                           fix="check the path (rins-cal simulate or rins-cal import makes one)")
    try:
        with open(path, "rb") as fh:
            info = _scan(path, fh)
            if "meta" not in info or "dtheta" not in info or "dv" not in info:
                missing = sorted({"meta", "dtheta", "dv"} - set(info))
                raise DatasetError(f"not a rins-cal dataset: members {missing} are missing", source=path,
                                   fix=f"a dataset is an .npz with at least dtheta, dv and meta; see {_DOC}")
            with zipfile.ZipFile(fh) as zf:
                with zf.open("meta.npy") as f:
                    raw = np.lib.format.read_array(f, allow_pickle=False)
            text = raw[()] if raw.shape == () else raw
            meta = json.loads(text.decode("utf-8") if isinstance(text, bytes) else str(text))
    except DatasetError:
        raise
    except (*_DAMAGED, KeyError, json.JSONDecodeError) as exc:
        raise DatasetError(f"the file is truncated or corrupt, or not a dataset ({type(exc).__name__}: {exc})",
                           source=path, fix="copy or regenerate the file; a partial file is never read") from None
    if not isinstance(meta, dict) or meta.get("format") != FORMAT:
        fmt = meta.get("format") if isinstance(meta, dict) else None
        raise DatasetError(f"not a rins-cal dataset (meta format {fmt!r})", source=path, key="meta.format",
                           fix=f"set meta['format'] = '{FORMAT}'; see {_DOC}")
    if meta.get("version") not in (1, VERSION):
        raise DatasetError(f"dataset format version {meta.get('version')!r}; this rins-cal reads versions 1 and "
                           f"{VERSION}", source=path, key="meta.version",
                           fix=f"set meta['version'] = {VERSION} and follow {_DOC}, or regenerate the file")
    validate_meta(meta, source=path)
    n = int(meta["n_samples"])
    required = {"dtheta", "dv"} | ({"q_ns", "label", "turn"} if meta["version"] == 1 else set())
    missing = sorted(required - set(info))
    if missing:
        raise DatasetError(f"required members {missing} are missing (format version {meta['version']})",
                           source=path, fix=f"add them; see {_DOC}")
    wanted = [k for k in _FIELDS if k in info and (members is None or k in members or k in ("dtheta", "dv"))]
    for k in wanted:
        m = info[k]
        dtype, width = _ARRAYS[k]
        shape = (n, width) if width else (n,)
        if m.stored and (tuple(m.shape) != shape or m.dtype != np.dtype(dtype) or m.fortran):
            raise DatasetError(f"member {k!r} is {tuple(m.shape)} {m.dtype}{' Fortran order' if m.fortran else ''}, "
                               f"the schema wants {shape} {np.dtype(dtype)} (C order; n_samples = {n})",
                               source=path, key=k, fix=f"write it as np.ascontiguousarray(x, np.{np.dtype(dtype)}); "
                                                       f"see {_DOC}")
    arrays = {}
    try:
        load = [k for k in wanted if not (mmap and info[k].stored)]
        if load:
            with np.load(path, allow_pickle=False) as z:
                for k in load:
                    arrays[k] = z[k]
        mapped = [k for k in wanted if k not in arrays]
        for k in mapped:
            m = info[k]
            arrays[k] = np.memmap(path, dtype=m.dtype, mode="r", offset=m.array_offset, shape=tuple(m.shape))
            if not verify:
                arrays[k]._rins_member = (path, m)
        if verify and mapped:
            from .parallel import Forked
            big = sum(arrays[k].nbytes for k in mapped) >= _FORK_BYTES
            check = Forked(_verify_all, path, [(k, arrays[k], info[k]) for k in mapped],
                           fork=alongside is not None and big)
            try:
                if alongside is not None:
                    alongside()
            finally:
                check.result()                         # a corrupt member is the error reported
            for k in mapped:
                arrays[k]._rins_verified = True       # CRC and finiteness: checks need not look again
    except _DAMAGED as exc:
        raise DatasetError(f"the file is truncated or corrupt ({type(exc).__name__}: {exc})", source=path,
                           fix="copy or regenerate the file; a partial file is never read") from None
    for k in load:
        dtype, width = _ARRAYS[k]
        shape = (n, width) if width else (n,)
        if arrays[k].shape != shape or arrays[k].dtype != dtype:
            raise DatasetError(f"member {k!r} has shape {arrays[k].shape} {arrays[k].dtype}, the schema wants "
                               f"{shape} {np.dtype(dtype)} (n_samples = {n})", source=path, key=k,
                               fix=f"see {_DOC}")
    for k in ("dtheta", "dv", "t_stamp", "encoder", "temperature", "q_ns"):
        if k in load:
            _check_finite(arrays[k], k, path)
    if "t_stamp" in arrays and ("t_stamp" in load or verify) and n > 1:
        _check_monotonic(arrays["t_stamp"], path)
    return ImuData(arrays["dtheta"], arrays["dv"], arrays.get("q_ns"), arrays.get("label"), arrays.get("turn"),
                   float(meta["rate_hz"]), meta, t_stamp=arrays.get("t_stamp"), encoder=arrays.get("encoder"),
                   temperature=arrays.get("temperature"))


def _nonfinite_rows(a: np.ndarray) -> np.ndarray:
    """The rows of ``a`` holding NaN or inf (none for a member not floating-point); the sum
    (no temporary, one pass) is finite for finite data, and only a non-finite sum (or an
    overflow) looks closer."""
    if a.dtype.kind != "f" or math.isfinite(float(np.add.reduce(a, axis=None))):
        return np.empty(0, dtype=np.intp)
    return np.flatnonzero(~np.isfinite(a).reshape(len(a), -1).all(axis=1))


def _header_crc(path: Path, m) -> int:
    """The CRC-32 of member ``m``'s .npy header: the start of the member's CRC, which the
    mapped array's bytes continue."""
    with open(path, "rb") as fh:
        fh.seek(m.data_start)
        return zlib.crc32(fh.read(m.array_offset - m.data_start))


def _crc_error(name: str, path) -> "DatasetError":
    return DatasetError(f"member {name!r} fails its CRC-32 check: the file is corrupt", source=path, key=name,
                        fix="copy or regenerate the file; results from it must not be used")


def _check_finite(a: np.ndarray, name: str, source, row0: int = 0) -> None:
    """NaN or inf in ``a`` refused, naming the first sample (:func:`_nonfinite_rows`)."""
    bad = _nonfinite_rows(a)
    if bad.size:
        row = row0 + int(bad[0])
        raise DatasetError(f"member {name!r} contains NaN or infinite values (first at sample {row})", source=source,
                           key=name, fix="remove or repair the samples before writing the dataset")


#: bytes a verifying pass over a mapped member takes at once (CRC and finiteness on the same, cached, bytes)
_VERIFY_CHUNK = 1 << 22


#: mapped bytes from which the verifying pass runs in a forked process beside ``alongside``
_FORK_BYTES = 64 << 20


def _verify_all(path: Path, members: list) -> None:
    for name, a, m in members:
        _verify_mapped(path, name, a, m)


def _verify_mapped(path: Path, name: str, a: np.ndarray, m) -> None:
    """CRC-32 and finiteness of a memory-mapped member, in one pass over the mapping."""
    crc = _header_crc(path, m)
    rows = max(1, _VERIFY_CHUNK // max(1, a.itemsize * (a.size // max(1, len(a)))))
    for r0 in range(0, len(a), rows):
        part = a[r0:r0 + rows]
        crc = zlib.crc32(part, crc)
        _check_finite(part, name, path, r0)
    if crc & 0xFFFFFFFF != m.crc:
        raise _crc_error(name, path)


def _check_monotonic(t, source):
    bad = np.flatnonzero(np.diff(t) <= 0)
    if bad.size:
        k = int(bad[0])
        raise DatasetError(f"time stamps are not strictly increasing: sample {k + 1} at {t[k + 1]!r} s follows "
                           f"{t[k]!r} s", source=source, key="t_stamp",
                           fix="sort the record by time and remove repeated samples")


def content_id(path: str | Path) -> str:
    """A content id of a dataset file without a pass over its data: BLAKE2b-128 of the
    meta member and of each member's name, size and CRC-32 (from the zip directory).
    The CRCs are verified whenever the data are read, so a file that reads has the id of
    its content; two files with the same arrays and meta have the same id."""
    path = Path(path)
    h = hashlib.blake2b(digest_size=16)
    try:
        with zipfile.ZipFile(path) as zf:
            infos = sorted(zf.infolist(), key=lambda i: i.filename)
            for i in infos:
                h.update(f"{i.filename}\0{i.file_size}\0{i.CRC:08x}\n".encode())
            h.update(zf.read("meta.npy"))
    except (zipfile.BadZipFile, OSError, KeyError) as exc:
        raise DatasetError(f"cannot read the archive directory ({exc})", source=path) from None
    return "blake2b-128:" + h.hexdigest()


# ----------------------------------------------------------------------------- streaming

class _Checker:
    """The CRC-32 of memory-mapped members and the finiteness of their floating-point rows,
    block by block in row order, on a thread of its own (``zlib.crc32`` and numpy's sums
    release the GIL, so it runs beside imports, numba's start and a compiled ``nogil``
    consumer; it also touches the map's pages, so the consumer does not fault them in).
    :meth:`wait` blocks until a row is checked; nothing is copied (the blocks are views of
    the map)."""

    BLOCK = 1 << 18

    def __init__(self, names: tuple, arrays: list, members: list):
        import threading
        self.names, self.arrays, self.members = names, arrays, members
        self.n = len(arrays[0])
        self.rows = 0                       # rows checked in every member
        self.bad: dict = {k: [] for k in names}    # non-finite rows found, per member
        self.crc_ok: dict = {}
        self.error = None
        self.stopped = False
        self.taken = False
        self._cond = threading.Condition()
        threading.Thread(target=self._run, name="rins-cal-check", daemon=True).start()

    def _run(self):
        try:
            crcs = [_header_crc(path, m) for path, m in self.members]
            for r0 in range(0, self.n, self.BLOCK):
                if self.stopped:
                    return
                r1 = min(self.n, r0 + self.BLOCK)
                found = []
                for c, (k, a) in enumerate(zip(self.names, self.arrays)):
                    p = a[r0:r1]
                    crcs[c] = zlib.crc32(p, crcs[c])
                    bad = _nonfinite_rows(p)
                    if bad.size:
                        found.append((k, r0 + bad))
                with self._cond:
                    for k, rows in found:
                        self.bad[k].append(rows)
                    self.rows = r1
                    self._cond.notify_all()
            with self._cond:
                self.crc_ok = {k: (c & 0xFFFFFFFF) == m.crc for k, c, (_, m) in zip(self.names, crcs, self.members)}
                self._cond.notify_all()
        except BaseException as exc:        # noqa: BLE001 - handed to the consumer
            with self._cond:
                self.error = exc
                self._cond.notify_all()

    def wait(self, row: int, *, crc: bool = False) -> None:
        """Until rows ``0 .. row`` are checked (``crc``: the whole members, their CRCs
        known); a failure of the thread raised here."""
        with self._cond:
            while self.error is None and (self.rows < row or (crc and not self.crc_ok)):
                self._cond.wait()
        if self.error is not None:
            raise self.error

    def first_bad(self, name: str, r0: int, r1: int):
        """The first non-finite row of ``name`` in ``r0 .. r1`` (checked), or None."""
        for rows in self.bad[name]:
            inside = rows[(rows >= r0) & (rows < r1)]
            if inside.size:
                return int(inside[0])
        return None


def check_ahead(data: ImuData, names=("dtheta", "dv")) -> None:
    """Start checking the memory-mapped members ``names`` of ``data`` (CRC-32, finiteness)
    now, on a thread, for the next :func:`iter_chunks` over them: a command calls this
    right after :func:`read_dataset` so the check runs while it imports and sets up."""
    arrays = [getattr(data, k) for k in names]
    infos = [getattr(a, "_rins_member", None) for a in arrays]
    mapped = [i for i, info in enumerate(infos) if info is not None]
    if mapped:
        arrays[mapped[0]]._rins_checker = _Checker(tuple(names[i] for i in mapped), [arrays[i] for i in mapped],
                                                   [infos[i] for i in mapped])


def iter_chunks(data: ImuData, start: int = 0, stop: int | None = None, chunk: int = 1 << 21,
                names=("dtheta", "dv")):
    """Yield ``(offset, [array chunk per name])`` for samples ``start .. stop`` in chunks of
    ``chunk`` rows (``offset`` counts from ``start``). Memory-mapped members of a file
    (``read_dataset(..., mmap=True)``) are CRC-checked in the same pass, in row order over
    the whole member (the rows outside ``start .. stop`` are read for the check only), and
    a mismatch raises :class:`DatasetError` after the last chunk; a chunk is handed out
    only once its rows are checked for NaN and inf. The check runs on a thread ahead of the
    caller (:class:`_Checker`; started earlier by :func:`check_ahead`, or here), so a
    compiled ``nogil`` consumer overlaps the reading; the same checks, the same chunks."""
    n = data.n
    stop = n if stop is None else stop
    arrays = [getattr(data, k) for k in names]
    mapped = tuple(k for k, a in zip(names, arrays) if getattr(a, "_rins_member", None) is not None)
    checker = None
    if mapped:
        first = getattr(data, mapped[0])
        checker = getattr(first, "_rins_checker", None)
        if checker is None or checker.taken or checker.names != mapped:
            check_ahead(data, mapped)
            checker = first._rins_checker
        checker.taken = True                 # one consumer a check: a second stream starts its own
        del first._rins_checker
    finished = False
    try:
        for c0 in range(start, stop, chunk):
            c1 = min(stop, c0 + chunk)
            if checker is not None:
                checker.wait(c1)
                for k in mapped:
                    row = checker.first_bad(k, c0, c1)
                    if row is not None:
                        raise DatasetError(f"member {k!r} contains NaN or infinite values (first at sample {row})",
                                           source=getattr(data, k)._rins_member[0], key=k,
                                           fix="remove or repair the samples")
            yield c0 - start, [a[c0:c1] for a in arrays]
        finished = True
    finally:
        if checker is not None and not finished:
            checker.stopped = True           # a consumer that stops early (or failed): the thread ends
    if checker is not None:
        checker.wait(n, crc=True)
        for k in mapped:
            if not checker.crc_ok[k]:
                raise _crc_error(k, getattr(data, k)._rins_member[0])


# ----------------------------------------------------------------------------- docs

#: the documented way to write a dataset without rins-cal (run by the tests)
WRITE_EXAMPLE = """
import json
import numpy as np

rate, n = 100.0, 60_000                               # 10 min at 100 Hz
lat, lon, alt = np.radians(36.35), np.radians(127.38), 100.0
w_ie, g = 7.292115e-5, 9.7982                         # IMU axes = east, north, up
dtheta = np.tile([0.0, w_ie * np.cos(lat), w_ie * np.sin(lat)], (n, 1)) / rate   # rad
dv = np.tile([0.0, 0.0, g], (n, 1)) / rate                                       # m/s
meta = {"format": "rins-cal dataset", "version": 2, "n_samples": n, "rate_hz": rate,
        "site": {"lat": lat, "lon": lon, "alt": alt}, "date": "2024-05-01",
        "truth": {"q_ns0": [1.0, 0.0, 0.0, 0.0]}}    # optional: navigate starts here without --init
np.savez("my.npz", dtheta=dtheta, dv=dv, t_stamp=(np.arange(n) + 1.0) / rate,
         meta=np.array(json.dumps(meta)))
"""

_BEGIN = "<!-- BEGIN generated: dataset schema (python -m rins_cal.dataset docs/file-formats.md) -->"
_END = "<!-- END generated: dataset schema -->"


def _type_text(node) -> str:
    if "const" in node:
        return f"= {json.dumps(node['const'])}"
    if "enum" in node:
        return "one of " + ", ".join(json.dumps(v) for v in node["enum"])
    t = node.get("type", "")
    if isinstance(t, list):
        t = " or ".join(t)
    if t == "array" and "items" in node:
        inner = _type_text(node["items"])
        t = f"array of {inner}" if inner else "array"
    return t


def render_schema_markdown() -> str:
    """The dataset schema as Markdown (the generated section of docs/file-formats.md)."""
    s = load_schema()
    out = [_BEGIN, "", f"## Dataset (`.npz`, format version {VERSION})", "", s["description"], "",
           "Members (`n` = `meta.n_samples`; every array C-ordered, one row per sample interval "
           "k, which covers [k dt, (k+1) dt] with dt = 1 / `rate_hz`):", "",
           "| member | required | shape, type | unit | frame | meaning |", "|---|---|---|---|---|---|"]
    for name, m in s["x-members"].items():
        req = "yes" if m["required"] else ("no (yes in version 1)" if m.get("required_in_version_1") else "no")
        shape = "(" + ", ".join(str(x) for x in m["shape"]) + ("," if len(m["shape"]) == 1 else "") + ")"
        out.append(f"| `{name}` | {req} | {shape} {m['dtype']} | {m['unit']} | {m['frame']} | {m['description']} |")
    out += ["", "Meta keys (the JSON document in `meta`; nested keys written `a.b`):", "",
            "| key | required | type | unit, frame | meaning |", "|---|---|---|---|---|"]

    def walk(props, required, prefix):
        for key, node in props.items():
            unit = ", ".join(x for x in (node.get("x-unit", ""), node.get("x-frame", "")) if x)
            out.append(f"| `{prefix}{key}` | {'yes' if key in required else 'no'} | {_type_text(node)} | {unit} | "
                       f"{node.get('description', '')} |")
            if node.get("type") == "object" and "properties" in node:
                walk(node["properties"], node.get("required", []), f"{prefix}{key}.")

    walk(s["properties"], s["required"], "")
    out += ["", "Segment `kind` coding: **0 = stop**, **1 = turn**. In a stop `axis_b` is `[0, 0, 0]` and `rate` 0; "
            "the IMU attitude through segment i is `mat_bs(t) = R(axis_b, rate (t - t0)) mat_bs0` with R the "
            "rotation about the base axis. A sample belongs to the segment holding its interval; a sample "
            "wholly inside stop i carries `label[i]`, one that is turning or spans a boundary -1.",
            "", "Checks on reading: the meta document against the schema (a missing required key names the "
            "key and what to put there), every number finite, the segment table in order and contiguous, "
            "member shapes and types against `n_samples`, increments and channels finite, time stamps "
            "strictly increasing, and the CRC-32 of every member read. Schema file: "
            "`rins_cal/schemas/dataset.schema.json` (JSON Schema 2020-12; `x-members` lists the arrays).", "",
            "A dataset written with numpy and json alone (a level IMU whose axes are east, north, up; "
            "this snippet is run by the tests, and `rins-cal navigate my.npz` reads the file):", "",
            "```python", WRITE_EXAMPLE.strip(), "```", "", _END]
    return "\n".join(out)


def update_docs(path) -> bool:
    """Replace the generated sections of ``path``: the dataset schema
    (:func:`render_schema_markdown`) and the mapping file of ``rins-cal import``
    (:func:`rins_cal.logio.render_mapping_markdown`). Returns True when the file changed."""
    from . import logio

    path = Path(path)
    text = new = path.read_text(encoding="utf-8")
    for begin, end, render in ((_BEGIN, _END, render_schema_markdown),
                               (logio._BEGIN, logio._END, logio.render_mapping_markdown)):
        i, j = new.find(begin), new.find(end)
        if i < 0 or j < 0:
            raise SystemExit(f"{path}: markers {begin!r} .. {end!r} not found")
        new = new[:i] + render() + new[j + len(end):]
    if new != text:
        path.write_text(new, encoding="utf-8")
    return new != text


if __name__ == "__main__":  # pragma: no cover
    for p in sys.argv[1:] or ["docs/file-formats.md"]:
        print(f"{p}: {'updated' if update_docs(p) else 'up to date'}")
