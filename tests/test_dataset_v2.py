"""Dataset format version 2: a third party writes one from the documented schema alone,
every command that reads datasets reads it; the schema is checked on reading; version 1
still reads; memory-mapped members are CRC-checked while navigate streams them."""
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from rins_cal.cli import main
from rins_cal.config import InputError
from rins_cal.dataset import (WRITE_EXAMPLE, DatasetError, content_id, iter_chunks, read_dataset,
                              render_schema_markdown, update_docs, write_dataset)

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "datasets" / "cal-dwell-zyy-coil-1hz.npz"


def _third_party(path, *, drop=None, meta_edit=None, n=None):
    """Write a dataset the way the docs say, with numpy and json only. The numbers are the
    shipped calibration record's raw arrays (read with np.load: no rins-cal code)."""
    with np.load(SHIPPED) as z:
        src = json.loads(str(z["meta"]))
        dtheta, dv, q_ns = z["dtheta"], z["dv"], z["q_ns"]
    n = n or len(dtheta)
    rate = 1.0
    t = (np.arange(n) + 1.0) / rate + np.random.default_rng(0).uniform(-1e-3, 1e-3, n)
    meta = {
        "format": "rins-cal dataset", "version": 2, "n_samples": n, "rate_hz": rate,
        "site": {"lat": src["site"]["lat"], "lon": src["site"]["lon"], "alt": 100.0},
        "date": "2023-01-01",
        "segments": {k: src["segments"][k] for k in ("t0", "duration", "kind", "axis_b", "rate", "mat_bs0",
                                                     "label", "turn", "field_b")},
        "procedure": {"name": "my-procedure", "estimate": src["procedure"]["estimate"]},
        "truth": {"q_ns0": [1.0, 0.0, 0.0, 0.0]},
    }
    if meta_edit:
        meta_edit(meta)
    members = {"dtheta": dtheta[:n], "dv": dv[:n], "t_stamp": t, "q_ns": q_ns[:n],
               "encoder": np.zeros((n, 2)), "temperature": np.full(n, 300.0)}
    for k in drop or ():
        members.pop(k)
    np.savez(path, **members, meta=np.array(json.dumps(meta)))
    return path


@pytest.fixture(scope="module")
def third(tmp_path_factory):
    return _third_party(tmp_path_factory.mktemp("tp") / "third.npz")


def test_third_party_dataset_reads_everywhere(third, tmp_path, capsys):
    d = read_dataset(third)
    assert d.meta["version"] == 2 and d.t_stamp is not None and d.encoder.shape == (d.n, 2)
    assert d.label is None and d.turn is None           # optional in version 2
    assert main(["navigate", str(third)]) == 0
    assert "TRMS" in capsys.readouterr().out
    cal = tmp_path / "cal.json"
    assert main(["fit", str(third), "-o", str(cal), "--prior", "jo2023"]) == 0
    doc = json.loads(cal.read_text())
    assert doc["dataset"]["content_id"] == content_id(third) and doc["dataset"]["sha256"] is None
    assert main(["align", str(third), "--duration", "20 min"]) == 0
    small = _third_party(tmp_path / "small.npz", n=2000)
    assert main(["export", str(small), "-o", str(tmp_path / "log.csv")]) == 0
    capsys.readouterr()


def test_missing_required_meta_key_names_it(tmp_path, capsys):
    p = _third_party(tmp_path / "nosite.npz", n=1000, meta_edit=lambda m: m.pop("site"))
    with pytest.raises(DatasetError, match="required meta key 'site' is missing") as e:
        read_dataset(p)
    assert e.value.key == "meta.site" and "lat" in e.value.fix
    assert main(["navigate", str(p)]) == 2
    err = capsys.readouterr().err
    assert "site" in err and "Traceback" not in err


@pytest.mark.parametrize("edit, words", [
    (lambda m: m["site"].pop("alt"), "'alt' is missing"),
    (lambda m: m.update(version=3), "version 3"),
    (lambda m: m.update(date="yesterday"), "meta.date"),
    (lambda m: m["segments"]["t0"].__setitem__(3, float("nan")), "NaN"),
    (lambda m: m["segments"]["kind"].__setitem__(1, 7), "meta.segments.kind"),
    (lambda m: m["segments"]["t0"].__setitem__(4, 1.0), "contiguous"),
    (lambda m: m["segments"]["kind"].__setitem__(40, 5), "meta.segments.kind.40"),   # past the sampled rows
    (lambda m: m["segments"]["label"].__setitem__(45, -3), "meta.segments.label.45"),
    (lambda m: m["segments"]["mat_bs0"].__setitem__(30, [[1.0, 0.0], [0.0, 1.0]]), "meta.segments.mat_bs0"),
    (lambda m: m["segments"]["axis_b"][44].__setitem__(1, float("inf")), r"meta.segments.axis_b\[44\]\[1\]"),
    (lambda m: m["segments"]["rate"].pop(), "entries"),
    (lambda m: m.update(format="something"), "not a rins-cal dataset"),
])
def test_bad_meta_refused_with_key(tmp_path, edit, words):
    p = _third_party(tmp_path / "bad.npz", n=1000, meta_edit=edit)
    with pytest.raises(InputError, match=words):
        read_dataset(p)


def test_bad_members_refused(tmp_path):
    p = _third_party(tmp_path / "nodv.npz", n=500, drop=["dv"])
    with pytest.raises(DatasetError, match="missing"):
        read_dataset(p)
    p = tmp_path / "f32.npz"
    with np.load(_third_party(tmp_path / "ok.npz", n=500)) as z:
        parts = {k: z[k] for k in z.files}
    np.savez(p, **{**parts, "dtheta": parts["dtheta"].astype(np.float32)})
    with pytest.raises(DatasetError, match="float64"):
        read_dataset(p)
    t = parts["t_stamp"].copy()
    t[10] = t[9]
    np.savez(p, **{**parts, "t_stamp": t})
    with pytest.raises(DatasetError, match="not strictly increasing"):
        read_dataset(p)
    dth = parts["dtheta"].copy()
    dth[7, 1] = np.inf
    np.savez(p, **{**parts, "dtheta": dth})
    with pytest.raises(DatasetError, match="sample 7"):
        read_dataset(p)
    with pytest.raises(DatasetError, match="sample 7"):
        list(iter_chunks(read_dataset(p, mmap=True), chunk=64))
    with pytest.raises(DatasetError, match="directory"):
        read_dataset(tmp_path)


def test_version_1_still_reads():
    d = read_dataset(SHIPPED)
    assert d.meta["version"] == 1 and d.q_ns.shape == (d.n, 4) and d.label.dtype == np.int8
    m = read_dataset(SHIPPED, mmap=True, members=())
    assert m.q_ns is None and isinstance(m.dtheta, np.memmap) and np.array_equal(m.dtheta, d.dtheta)


def test_write_read_round_trip_v2(tmp_path):
    d = read_dataset(_third_party(tmp_path / "a.npz", n=3000))
    p = write_dataset(tmp_path / "b.npz", d)
    r = read_dataset(p)
    for k in ("dtheta", "dv", "t_stamp", "encoder", "temperature", "q_ns"):
        assert np.array_equal(getattr(d, k), getattr(r, k))
    assert r.label is None and r.meta["version"] == 2
    assert content_id(p) == content_id(write_dataset(tmp_path / "c.npz", r))
    r.meta["date"] = "2023-01-02"
    assert content_id(p) != content_id(write_dataset(tmp_path / "d.npz", r))
    r.meta.pop("site")
    with pytest.raises(DatasetError, match="site"):
        write_dataset(tmp_path / "e.npz", r)
    assert not (tmp_path / "e.npz").exists()


def test_streamed_crc_catches_corruption(tmp_path, capsys):
    p = _third_party(tmp_path / "c.npz", n=20000)
    with zipfile.ZipFile(p) as zf:
        off = zf.getinfo("dv.npy").header_offset
    raw = bytearray(p.read_bytes())
    raw[off + 400 + 8 * 3 * 12345] ^= 0x01          # one bit of one velocity increment, past the headers
    bad = tmp_path / "bad.npz"
    bad.write_bytes(bytes(raw))
    d = read_dataset(bad, mmap=True)                # mapping reads nothing yet
    with pytest.raises(DatasetError, match="CRC-32"):
        list(iter_chunks(d, 100, 5000, chunk=1024))  # a partial stream still checks the whole member
    assert main(["navigate", str(bad)]) == 2
    assert "CRC-32" in capsys.readouterr().err
    with pytest.raises(DatasetError, match="truncated or corrupt"):
        read_dataset(bad)                           # a full read: zipfile's own CRC check
    good = read_dataset(p, mmap=True)
    assert sum(len(c[0]) for _, c in iter_chunks(good, 3, 19999, chunk=1000)) == 19996


def test_file_format_docs_are_generated(tmp_path):
    copy = tmp_path / "file-formats.md"
    copy.write_text((ROOT / "docs" / "file-formats.md").read_text())
    assert render_schema_markdown() in copy.read_text()
    assert not update_docs(copy), "docs/file-formats.md is stale: run python -m rins_cal.dataset docs/file-formats.md"


def test_documented_snippet_writes_a_dataset_navigate_reads(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    exec(compile(WRITE_EXAMPLE, "docs/file-formats.md", "exec"), {})
    assert main(["navigate", "my.npz"]) == 0
    out = capsys.readouterr().out
    assert "TRMS" in out


def test_checks_run_ahead_on_a_thread_block_by_block(tmp_path, monkeypatch):
    """check_ahead starts the CRC and finiteness check of the mapped increments on a thread;
    iter_chunks hands out the same chunks as slicing, each once its rows are checked, with
    the check's blocks not aligned to the chunks; a NaN is named at its own sample whichever
    block found it, an early stop ends the thread, and a second stream starts its own check."""
    import rins_cal.dataset as ds
    monkeypatch.setattr(ds._Checker, "BLOCK", 1000)
    p = _third_party(tmp_path / "ok.npz", n=5000)
    d = read_dataset(p, mmap=True)
    ds.check_ahead(d)
    checker = d.dtheta._rins_checker
    got = list(iter_chunks(d, 3, 4999, chunk=777))
    assert not hasattr(d.dtheta, "_rins_checker") and checker.crc_ok == {"dtheta": True, "dv": True}
    assert np.array_equal(np.concatenate([c[0] for _, c in got]), np.asarray(d.dtheta[3:4999]))
    assert [o for o, _ in got] == list(range(0, 4996, 777))
    stream = iter_chunks(d, 0, None, chunk=500)      # its own check, stopped early
    next(stream)
    stream.close()
    with np.load(p) as z:
        parts = {k: z[k] for k in z.files}
    parts["dv"][2500, 2] = np.nan                    # in the third block, in the fourth chunk of 777
    bad = tmp_path / "nan.npz"
    np.savez(bad, **parts)
    seen = []
    with pytest.raises(DatasetError, match="'dv' contains NaN.*sample 2500"):
        for o, _ in iter_chunks(read_dataset(bad, mmap=True), chunk=777):
            seen.append(o)
    assert seen == [0, 777, 1554]                    # the chunk holding the NaN is never handed out


def test_schema_check_remembered_by_content(tmp_path, monkeypatch):
    """A meta document the schema passed is remembered by content (SHA-256 of the schema file
    and the document checked), so a later read skips jsonschema; a document that failed is
    never remembered, another schema is another key, and a cache that cannot be written is
    skipped."""
    import rins_cal.dataset as ds

    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    good = _third_party(tmp_path / "good.npz", n=1000)
    read_dataset(good)                                      # checked by jsonschema, remembered
    keys = (tmp_path / "cache" / "rins-cal" / "passed-meta.txt").read_text().split()
    assert len(keys) == 1 and len(keys[0]) == 64

    def no_jsonschema():
        raise AssertionError("jsonschema consulted for a document it passed before")

    monkeypatch.setattr(ds, "_validator", no_jsonschema)
    read_dataset(good)                                      # the same document: not checked again
    bad = _third_party(tmp_path / "bad.npz", n=1000, meta_edit=lambda m: m.update(date="yesterday"))
    with pytest.raises(AssertionError, match="consulted"):  # a new document: jsonschema runs
        read_dataset(bad)
    monkeypatch.undo()
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    for _ in range(2):                                      # a failure is never remembered
        with pytest.raises(InputError, match="meta.date"):
            read_dataset(bad)
    assert (tmp_path / "cache" / "rins-cal" / "passed-meta.txt").read_text().split() == keys
    # another schema file: another key, so the check runs again
    monkeypatch.setattr(ds, "_schema_digest", lambda: b"another schema")
    assert ds._passed_key(ds._sampled(json.loads(str(np.load(good)["meta"])))) not in keys
    monkeypatch.undo()
    # a cache that cannot be written: the check runs and the read succeeds
    (tmp_path / "file").write_text("not a folder")
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "file"))
    assert read_dataset(good).n == 1000
    # bounded: the most recent entries kept
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "many"))
    for i in range(ds._PASSED_KEEP + 5):
        ds._note_passed(f"{i:064x}")
    kept = (tmp_path / "many" / "rins-cal" / "passed-meta.txt").read_text().split()
    assert len(kept) == ds._PASSED_KEEP and kept[-1] == f"{ds._PASSED_KEEP + 4:064x}"
