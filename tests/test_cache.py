"""Cache file: exact round trip, content-addressed paths, refusal of bad files, atomic write."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.sparse as sp
from test_compile import hand_design, small_model, small_spec_text

from ccgmpc.data import hdf5
from ccgmpc.data.artifacts import SCHEMA_VERSION, Artifacts, CacheError
from ccgmpc.data.conic import ConicProblem
from ccgmpc.data.reader import read_artifacts, summary
from ccgmpc.offline.cache_writer import cache_path, write_artifacts
from ccgmpc.offline.compile import problem_family
from ccgmpc.offline.pipeline import assemble_artifacts
from ccgmpc.sets import CCG


@pytest.fixture(scope="module")
def artifacts() -> Artifacts:
    model = small_model(axes=1)
    design = hand_design(model, "robust")
    problems = problem_family(model, design)
    return assemble_artifacts(
        model, small_spec_text(axes=1), design, problems, {"spec": 0.01, "compile": 0.5}
    )


@pytest.fixture
def written(tmp_path: Path, artifacts: Artifacts) -> Path:
    return write_artifacts(tmp_path / "a.h5", artifacts)


def _same_sets(xs: tuple[CCG, ...], ys: tuple[CCG, ...]) -> bool:
    return len(xs) == len(ys) and all(x.equals(y) for x, y in zip(xs, ys, strict=True))


def _same_problem(p: ConicProblem, q: ConicProblem) -> bool:
    sparse_equal = all(
        getattr(p, k).shape == getattr(q, k).shape and (getattr(p, k) != getattr(q, k)).nnz == 0
        for k in ("P", "A")
    )
    dense_equal = all(np.array_equal(getattr(p, k), getattr(q, k)) for k in ("q", "b0", "Bx"))
    meta = ("index", "role", "cones", "u_slice", "x_slice", "n_u", "n_x")
    return sparse_equal and dense_equal and all(getattr(p, k) == getattr(q, k) for k in meta)


def test_round_trip_is_exact(written: Path, artifacts: Artifacts) -> None:
    back = read_artifacts(written)
    for key in ("A", "B", "K", "P", "Q", "R", "A_cl"):
        assert np.array_equal(getattr(back, key), getattr(artifacts, key)), key
    for key in ("name", "spec_text", "spec_hash", "mode", "Ts", "N", "n_horizons", "groups"):
        assert getattr(back, key) == getattr(artifacts, key), key
    for key in ("state_labels", "input_labels", "timings", "package_version", "schema_version"):
        assert getattr(back, key) == getattr(artifacts, key), key
    assert _same_sets((back.X, back.U, back.D), (artifacts.X, artifacts.U, artifacts.D))
    d, e = back.design, artifacts.design
    assert (d.mode, d.terminal_method, d.timings) == (e.mode, e.terminal_method, e.timings)
    assert _same_sets(d.sequence, e.sequence) and len(d.sequence) == 7
    assert _same_sets(d.tightened, e.tightened) and len(d.tightened) == 6
    assert d.certificate == e.certificate
    h, g = d.handover, e.handover
    assert (h.lqr_allowed, h.reason, h.tol) == (g.lqr_allowed, g.reason, g.tol)
    assert np.array_equal(h.box_lo, g.box_lo) and np.array_equal(h.box_hi, g.box_hi)
    assert np.array_equal(h.inner_map, g.inner_map)
    assert len(back.problems) == len(artifacts.problems) == 6
    assert all(_same_problem(p, q) for p, q in zip(back.problems, artifacts.problems, strict=True))
    assert isinstance(back.problems[0].P, sp.csc_matrix)


def test_layout(written: Path) -> None:
    with h5py.File(written) as f:
        meta = f["meta"].attrs
        assert meta["format"] == "ccgmpc" and meta["schema_version"] == SCHEMA_VERSION
        assert bool(meta["complete"])
        assert sorted(f) == ["design", "meta", "model", "problems", "sets", "spec", "timings"]
        assert sorted(f["sets"]) == ["D", "U", "X"]
        assert list(f["design/sequence"]) == [f"{j:03d}" for j in range(7)]
        assert sorted(f["design"]) == ["certificate", "handover", "sequence", "tightened"]
        assert "inner_map" in f["design/handover"]


def test_summary_counts(artifacts: Artifacts) -> None:
    info = summary(artifacts)
    rows = {r["set"]: r for r in info["sets"]}
    assert rows["U"]["blocks"] == "l2:1×1"
    seq6 = artifacts.design.sequence[6]
    n_l2 = sum(1 for k, _ in seq6.cones if k == "l2")
    linf = seq6.n_generators - n_l2
    assert rows["sequence[6]"]["blocks"] == f"linf:{linf}, l2:1×{n_l2}"
    assert rows["sequence[6]"]["generators"] == artifacts.design.sequence[6].n_generators
    assert [p["index"] for p in info["problems"]] == list(range(1, 7))
    assert info["problems"][0]["rows"] == artifacts.problems[0].n_rows
    assert info["certificate"] == artifacts.design.certificate.lines()


def test_cache_path_follows_spec_text_and_mode(tmp_path: Path) -> None:
    text = small_spec_text(axes=1)
    p = cache_path("ti1", text, "robust", tmp_path)
    assert p.parent == tmp_path and p.name.startswith("ti1-") and p.suffix == ".h5"
    assert len(p.stem.split("-")[-1]) == 12
    assert cache_path("ti1", text, "robust", tmp_path) == p
    assert cache_path("ti1", small_spec_text(axes=1, Q=999.0), "robust", tmp_path) != p
    assert cache_path("ti1", text, "thesis", tmp_path) != p
    assert cache_path("a b/c", text).name.startswith("a_b_c-")


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(CacheError, match="no such cache file"):
        read_artifacts(tmp_path / "nope.h5")


def test_truncated_file_is_refused(written: Path, tmp_path: Path) -> None:
    data = written.read_bytes()
    for keep in (100, len(data) // 2):
        cut = tmp_path / f"cut{keep}.h5"
        cut.write_bytes(data[:keep])
        with pytest.raises(CacheError) as err:
            read_artifacts(cut)
        assert "\n" not in str(err.value)
        assert "truncated" in str(err.value) or "damaged" in str(err.value)


def test_not_hdf5(tmp_path: Path) -> None:
    path = tmp_path / "text.h5"
    path.write_text("hello")
    with pytest.raises(CacheError, match="not an HDF5 file or truncated"):
        read_artifacts(path)


def test_foreign_hdf5_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "foreign.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=np.arange(3))
    with pytest.raises(CacheError, match="not a ccgmpc cache file"):
        read_artifacts(path)


def test_wrong_schema_is_refused(written: Path) -> None:
    with h5py.File(written, "r+") as f:
        f["meta"].attrs["schema_version"] = 0
    with pytest.raises(CacheError) as err:
        read_artifacts(written)
    assert str(err.value).endswith(
        f"written by schema 0, this ccgmpc reads schema {SCHEMA_VERSION}; "
        "rebuild with `ccgmpc build --force`"
    )


def test_incomplete_is_refused(written: Path) -> None:
    with h5py.File(written, "r+") as f:
        del f["meta"].attrs["complete"]
    with pytest.raises(CacheError, match="incomplete"):
        read_artifacts(written)


def test_damaged_content_is_refused(written: Path) -> None:
    with h5py.File(written, "r+") as f:
        del f["design/sequence/003"]
    with pytest.raises(CacheError, match="checksum mismatch in design/sequence/003 "):
        read_artifacts(written)


def test_interrupted_write_leaves_nothing(
    tmp_path: Path, artifacts: Artifacts, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = []
    write = hdf5.write_record

    def explode(group: h5py.Group, record: object) -> None:
        if isinstance(record, ConicProblem):
            calls.append(record.index)
            if len(calls) == 3:
                raise KeyboardInterrupt
        write(group, record)

    monkeypatch.setattr(hdf5, "write_record", explode)
    target = tmp_path / "out" / "a.h5"
    with pytest.raises(KeyboardInterrupt):
        write_artifacts(target, artifacts)
    assert calls == [1, 2, 3]
    assert list(target.parent.iterdir()) == []


def test_interrupted_overwrite_keeps_the_old_file(
    written: Path, artifacts: Artifacts, monkeypatch: pytest.MonkeyPatch
) -> None:
    before = written.read_bytes()

    def explode(group: h5py.Group, record: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr(hdf5, "write_record", explode)
    with pytest.raises(CacheError, match=r"writing the cache file failed \(disk full\)"):
        write_artifacts(written, artifacts)
    assert written.read_bytes() == before
    assert list(written.parent.iterdir()) == [written]


def test_cache_does_not_import_cvxpy() -> None:
    code = "import sys, ccgmpc.data.reader; sys.exit('cvxpy' in sys.modules)"
    assert subprocess.run([sys.executable, "-c", code], check=False).returncode == 0
