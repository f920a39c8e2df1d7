"""Damaged, foreign and unwritable cache files: refused in one line, never a crash.

Every load of a damaged file runs in a subprocess, so a segfault or a Rust
panic counts as a failure rather than ending the test run.
"""

from __future__ import annotations

import fcntl
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import time
from collections import Counter
from collections.abc import Callable, Iterator
from pathlib import Path

import h5py
import numpy as np
import pytest
import scipy.linalg
from test_compile import small_spec_text
from typer.testing import CliRunner

import ccgmpc.offline.pipeline as pipeline
from ccgmpc.cli import app
from ccgmpc.data import hdf5
from ccgmpc.data.artifacts import CacheError
from ccgmpc.data.reader import read_artifacts
from ccgmpc.design.model import Model

STATES = [[0.0, 0.0, 0.0], [1.5, -0.5, 0.2], [-3.0, 1.0, -1.0], [0.3, 0.1, 0.0]]

# Loads each file in turn and prints one JSON line per file: {"refused": message} or
# {"u": [hex of every input bit]}; the states repeat to the file's dimension.
WORKER = textwrap.dedent(
    """
    import json, sys
    import numpy as np
    from ccgmpc.data.artifacts import CacheError
    from ccgmpc.runtime.controller import Controller
    states = json.loads(sys.argv[1])
    for path in sys.argv[2:]:
        try:
            c = Controller.load(path, solver="clarabel")
        except CacheError as err:
            out = {"refused": str(err)}
        else:
            xs = [np.resize(np.asarray(x, dtype=float), c.n_x) for x in states]
            out = {"u": [[float(v).hex() for v in c.step(x, 0).u] for x in xs],
                   "valid": c.certificate.valid, "summary": c.certificate.summary()}
        print(json.dumps(out), flush=True)
    """
)


def _load_all(paths: list[Path]) -> list[dict[str, object]]:
    """Run WORKER on ``paths``; a crash (signal, non-zero exit) fails the test."""
    proc = subprocess.run(
        [sys.executable, "-c", WORKER, json.dumps(STATES), *map(str, paths)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    lines = proc.stdout.splitlines()
    assert proc.returncode == 0, (
        f"loader crashed (exit {proc.returncode}) on {paths[len(lines)]}: {proc.stderr[-2000:]}"
    )
    return [json.loads(line) for line in lines]


@pytest.fixture(scope="module")
def spec_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("spec") / "ti1.yaml"
    path.write_text(small_spec_text(axes=1))
    return path


@pytest.fixture(scope="module")
def robust(spec_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A real robust build of the 1-axis triple integrator (about half a second)."""
    return pipeline.build(spec_file, "robust", tmp_path_factory.mktemp("cache")).path


@pytest.fixture(scope="module")
def thesis(spec_file: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    return pipeline.build(spec_file, "thesis", tmp_path_factory.mktemp("cache")).path


def _objects(path: Path) -> list[tuple[str, str | None]]:
    """Every (dataset, None) and (object, attribute) of the file, sorted."""
    found: list[tuple[str, str | None]] = []
    with h5py.File(path, "r") as f:

        def visit(name: str, obj: object) -> None:
            if isinstance(obj, h5py.Dataset) and obj.size and obj.dtype.itemsize:
                found.append((name, None))
            found.extend((name, a) for a in obj.attrs)  # type: ignore[attr-defined]

        f.visititems(visit)
    return sorted(found, key=lambda t: (t[0], t[1] or ""))


def _flip_value(value: object, rng: np.random.Generator) -> object:
    """``value`` with one bit flipped (strings stay ASCII, booleans are negated)."""
    if isinstance(value, bytes | str):
        raw = bytearray(value.encode() if isinstance(value, str) else value)
        raw[int(rng.integers(len(raw)))] ^= 1 << int(rng.integers(7))
        return raw.decode("latin-1") if isinstance(value, str) else bytes(raw)
    arr = np.array(value)
    if arr.dtype == bool:
        return ~arr
    flat = arr.reshape(-1).view(np.uint8)
    flat[int(rng.integers(flat.size))] ^= np.uint8(1 << int(rng.integers(8)))
    return arr.reshape(np.shape(value))


def _flip(path: Path, name: str, attr: str | None, rng: np.random.Generator) -> None:
    with h5py.File(path, "r+") as f:
        obj = f[name]
        if attr is not None:
            obj.attrs[attr] = _flip_value(obj.attrs[attr], rng)
        elif h5py.check_string_dtype(obj.dtype):
            obj[()] = _flip_value(obj.asstr()[()], rng)
        else:
            obj[...] = _flip_value(obj[()], rng)


def _reseal(path: Path) -> None:
    """Recompute the checksum, as a file damaged before sealing would carry."""
    with h5py.File(path, "r+") as f:
        hdf5.seal(f)


def _variant(src: Path, dst: Path, edit: Callable[[h5py.File], None], reseal: bool) -> Path:
    shutil.copyfile(src, dst)
    with h5py.File(dst, "r+") as f:
        edit(f)
    if reseal:
        _reseal(dst)
    return dst


def _fuzz(src: Path, out: Path, seed: int, n_logical: int, n_stored: int, n_raw: int) -> Counter:
    """``n_logical`` one-bit flips of datasets and attributes (through h5py), ``n_stored``
    in the stored bytes of datasets and ``n_raw`` anywhere in the file; every variant must
    be refused with one CacheError line or fly bitwise like ``src``.  Returns the outcomes
    by kind ("logical refused", "raw identical", …)."""
    rng = np.random.default_rng(seed)
    objects = _objects(src)
    picks = rng.choice(len(objects), size=n_logical, replace=n_logical > len(objects))
    paths: list[tuple[str, Path]] = []
    for i, pick in enumerate(sorted(picks)):
        name, attr = objects[pick]
        dst = out / f"flip{i:03d}.h5"
        shutil.copyfile(src, dst)
        _flip(dst, name, attr, rng)
        paths.append(("logical", dst))
    with h5py.File(src, "r") as f:
        stored = [
            (f[n].id.get_offset(), f[n].id.get_storage_size())
            for n, a in objects
            if a is None and f[n].id.get_offset() is not None and f[n].id.get_storage_size()
        ]
    data = src.read_bytes()
    for i in range(n_stored + n_raw):
        kind = "stored" if i < n_stored else "raw"
        offset, size = stored[int(rng.integers(len(stored)))] if i < n_stored else (0, len(data))
        raw = bytearray(data)
        raw[offset + int(rng.integers(size))] ^= 1 << int(rng.integers(8))
        dst = out / f"{kind}{i:03d}.h5"
        dst.write_bytes(bytes(raw))
        paths.append((kind, dst))
    intact, *variants = _load_all([src, *(p for _, p in paths)])
    assert "u" in intact
    outcomes: Counter = Counter()
    for (kind, path), result in zip(paths, variants, strict=True):
        assert result.get("u") == intact["u"] or "refused" in result, (path.name, result)
        if "refused" in result:
            assert "\n" not in str(result["refused"])
        outcomes[f"{kind} {'refused' if 'refused' in result else 'identical'}"] += 1
    return outcomes


def test_bit_flip_fuzz_is_refused_or_identical(robust: Path, tmp_path: Path) -> None:
    """30 seeded one-bit flips in datasets and attributes, 8 in the stored bytes of
    datasets and 12 anywhere in the file (HDF5 metadata, free space)."""
    outcomes = _fuzz(robust, tmp_path, 11, 30, 8, 12)
    assert outcomes["logical refused"] == 30


@pytest.mark.slow
def test_bit_flip_fuzz_large(cache_file: Path, tmp_path: Path) -> None:
    """The same on the phantom4pro build, 200 + 100 + 200 flips; prints the outcomes."""
    outcomes = _fuzz(cache_file, tmp_path, 12, 200, 100, 200)
    print(dict(sorted(outcomes.items())))
    assert outcomes["logical refused"] == 200


def _set_attr(name: str, attr: str, value: object) -> Callable[[h5py.File], None]:
    def edit(f: h5py.File) -> None:
        f[name].attrs[attr] = value

    return edit


def _set_entry(name: str, index: tuple[int, ...], value: float | None = None) -> Callable:
    """Set one entry (``index`` empty: the first non-zero one), or (value None) flip its
    lowest exponent bit (×2 or ÷2)."""

    def edit(f: h5py.File) -> None:
        arr = f[name][()]
        at = index if index else tuple(int(i[0]) for i in np.nonzero(arr))
        if value is None:
            arr.view(np.uint64)[at] ^= np.uint64(1 << 52)
        else:
            arr[at] = value
        f[name][...] = arr

    return edit


def _swap_indptr(f: h5py.File) -> None:
    p = f["problems/000/A/indptr"][()]
    p[1], p[2] = p[2] + 1, p[1]
    f["problems/000/A/indptr"][...] = p


def _fail_claim(name_prefix: str, margin: float | None = None) -> Callable[[h5py.File], None]:
    """Mark a claim failed, or (``margin`` given) give it that margin and keep it passed."""

    def edit(f: h5py.File) -> None:
        cert = json.loads(f["design/certificate"].asstr()[()])
        claim = next(c for c in cert["claims"] if c["name"].startswith(name_prefix))
        if margin is None:
            claim["passed"] = False
        else:
            claim["margin"] = margin
        del f["design/certificate"]
        f.create_dataset("design/certificate", data=json.dumps(cert))

    return edit


def _shift_u_slice(f: h5py.File) -> None:
    g = f["problems/001"]
    lo, hi = json.loads(g.attrs["u_slice"])
    g.attrs["u_slice"] = json.dumps([lo + 1, hi + 1])


TARGETED: dict[str, tuple[Callable[[h5py.File], None], str]] = {
    "K exponent": (_set_entry("model/K", (0, 1)), "model/K is not the LQR gain"),
    "K NaN": (_set_entry("model/K", (0, 0), np.nan), "model/K has non-finite entries"),
    "P exponent": (_set_entry("model/P", (2, 2)), "BᵀPA of P"),
    "A entry": (_set_entry("model/A", (0, 1)), "model/A does not match the stored spec"),
    "b0 inf": (_set_entry("problems/002/b0", (0,), np.inf), "b0 has non-finite entries"),
    "Bx flip": (_set_entry("problems/002/Bx", ()), "equality rows do not give"),
    "index out of range": (
        _set_entry("problems/000/A/indices", (3,), 10**6),
        "row indices outside",
    ),
    "indptr not monotone": (_swap_indptr, "indptr must rise"),
    "huge shape": (
        _set_attr("problems/000/P", "shape", np.array([2**40, 2**40], dtype=np.int64)),
        "indptr must have",
    ),
    "u_slice shifted": (_shift_u_slice, "u_slice"),
    # n_u = 2 makes the stored u_slice (3 wide) no whole number of inputs: either check may say so
    "n_u": (
        _set_attr("problems/000", "n_u", 2),
        r"n_u|u_slice \(\d+, \d+\) is not a range of whole",
    ),
    "Ts": (_set_attr("model", "Ts", 0.2), "Ts"),
    "claim failed": (_fail_claim("sequence"), "robust build with failed certificate claims"),
    "claim passed, negative": (_fail_claim("roa", margin=-0.5), "passed with a negative margin"),
}


def test_targeted_damage_is_refused_with_and_without_checksum(robust: Path, tmp_path: Path) -> None:
    """K, P, A, b₀, B_x, sparse indices, index pointers, a huge declared shape, u_slice,
    n_u, Ts and a certificate claim: refused by the checksum, and by the structural
    checks once the checksum is recomputed (the message names the check)."""
    sealed = [
        _variant(robust, tmp_path / f"t{i}.h5", edit, reseal=False)
        for i, (edit, _) in enumerate(TARGETED.values())
    ]
    resealed = [
        _variant(robust, tmp_path / f"r{i}.h5", edit, reseal=True)
        for i, (edit, _) in enumerate(TARGETED.values())
    ]
    results = _load_all(sealed + resealed)
    for (label, (_, _)), out in zip(TARGETED.items(), results[: len(sealed)], strict=True):
        assert "checksum mismatch in" in str(out.get("refused")), (label, out)
    for (label, (_, words)), out in zip(TARGETED.items(), results[len(sealed) :], strict=True):
        assert re.search(words, str(out.get("refused"))), (label, out)
        assert "\n" not in str(out["refused"])


def test_thesis_file_with_a_failed_claim_flies_as_not_certified(
    thesis: Path, tmp_path: Path
) -> None:
    """Decision: in thesis mode failed claims are legitimate, so a consistent file loads
    and reports NOT CERTIFIED; the LQR handover with a failed terminal claim is refused."""

    def lqr_despite_failed_terminal(f: h5py.File) -> None:
        # the thesis build keeps the handover off, so switch it on to have something to refuse
        _fail_claim("terminal")(f)
        f["design/handover"].attrs["lqr_allowed"] = True

    roa = _variant(thesis, tmp_path / "roa.h5", _fail_claim("roa"), reseal=True)
    term = _variant(thesis, tmp_path / "term.h5", lqr_despite_failed_terminal, reseal=True)
    intact, out_roa, out_term = _load_all([thesis, roa, term])
    assert "u" in intact and "u" in out_roa and out_roa["valid"] is False
    assert str(out_roa["summary"]).startswith("NOT CERTIFIED")
    assert "LQR handover is allowed although" in str(out_term.get("refused"))


def test_checksum_names_the_damaged_part(robust: Path, tmp_path: Path) -> None:
    damaged = _variant(robust, tmp_path / "k.h5", _set_entry("model/K", (0, 0)), reseal=False)
    with pytest.raises(CacheError, match=r"checksum mismatch in model/K \(damaged file\)"):
        read_artifacts(damaged)
    record = _variant(
        robust, tmp_path / "c.h5", _set_attr("meta", "checksum", "0" * 64), reseal=False
    )
    with pytest.raises(CacheError, match="checksum record of /meta"):
        read_artifacts(record)


def test_info_on_damaged_files_is_one_line(robust: Path, tmp_path: Path) -> None:
    truncated = tmp_path / "cut.h5"
    truncated.write_bytes(robust.read_bytes()[:5000])
    files = [
        truncated,
        _variant(robust, tmp_path / "k.h5", _set_entry("model/K", (0, 0)), reseal=False),
        _variant(robust, tmp_path / "n.h5", _set_entry("model/K", (0, 0), np.nan), reseal=True),
        _variant(robust, tmp_path / "i.h5", _swap_indptr, reseal=True),
        tmp_path,
    ]
    for path in files:
        result = CliRunner().invoke(app, ["info", str(path)])
        assert result.exit_code == 2, (path, result.output)
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (path, result.output)
        assert "Traceback" not in result.output


# ---------------------------------------------------------------------- cache hits
@pytest.fixture
def fresh(spec_file: Path, tmp_path: Path) -> tuple[Path, Path]:
    """A robust build in its own directory: (spec, cache file)."""
    return spec_file, pipeline.build(spec_file, "robust", tmp_path / "c").path


def test_foreign_files_are_not_cache_hits(
    fresh: tuple[Path, Path], thesis: Path, tmp_path: Path
) -> None:
    spec, path = fresh
    cache = path.parent
    assert pipeline.build(spec, "robust", cache).cache_hit
    shutil.copyfile(thesis, path)
    again = pipeline.build(spec, "robust", cache)
    assert not again.cache_hit and "thesis-mode build" in str(again.rebuilt_because)
    other = tmp_path / "ti2.yaml"
    other.write_text(small_spec_text(axes=2))
    shutil.copyfile(pipeline.build(other, "robust", tmp_path / "o").path, path)
    foreign = pipeline.build(spec, "robust", cache)
    assert not foreign.cache_hit and "another spec ('ti2')" in str(foreign.rebuilt_because)
    assert read_artifacts(path).name == "ti1"


def test_changed_code_or_constants_rebuild(
    fresh: tuple[Path, Path], monkeypatch: pytest.MonkeyPatch
) -> None:
    spec, path = fresh
    real = pipeline.code_fingerprint()
    assert read_artifacts(path).code_fingerprint == real
    constants = read_artifacts(path).build_constants
    assert constants == pipeline.build_constants() and constants["solver_margin"] == 1e-6
    monkeypatch.setattr(pipeline, "code_fingerprint", lambda: "0" * 64)
    again = pipeline.build(spec, "robust", path.parent)
    assert not again.cache_hit and "fingerprint differs" in str(again.rebuilt_because)
    monkeypatch.undo()
    changed = {**pipeline.build_constants(), "solver_margin": 2e-6}
    monkeypatch.setattr(pipeline, "build_constants", lambda: changed)
    assert pipeline.code_fingerprint.__wrapped__() != real


def test_cli_build_prints_why_it_rebuilt(fresh: tuple[Path, Path], thesis: Path) -> None:
    spec, path = fresh
    shutil.copyfile(thesis, path)
    result = CliRunner().invoke(
        app, ["build", str(spec), "--cache-dir", str(path.parent), "--no-codegen"]
    )
    assert result.exit_code == 0, result.output
    assert "rebuilt (the file holds a thesis-mode build" in result.output


# ---------------------------------------------------------------------- writes
@pytest.fixture
def no_design(monkeypatch: pytest.MonkeyPatch) -> list[str]:
    """Record (and forbid) the expensive stages."""
    calls: list[str] = []
    import ccgmpc.design.model

    def refuse(*args: object, **kwargs: object) -> None:
        calls.append("model")
        raise AssertionError("the model stage ran")

    monkeypatch.setattr(ccgmpc.design.model, "build_model", refuse)
    return calls


def _build_command(spec: Path, cache: Path) -> list[str]:
    """``ccgmpc build`` in a fresh interpreter (so that a crash is an exit status)."""
    code = "from ccgmpc.cli import app; app()"
    return [
        sys.executable,
        "-c",
        code,
        "build",
        str(spec),
        "--cache-dir",
        str(cache),
        "--no-codegen",
    ]


def _cli_build(spec: Path, cache: Path) -> tuple[int, list[str]]:
    """Exit code and the error lines of ``ccgmpc build`` (progress lines left out)."""
    result = CliRunner().invoke(
        app, ["build", str(spec), "--cache-dir", str(cache), "--no-codegen"]
    )
    assert "Traceback" not in result.output
    lines = result.output.strip().splitlines()
    return result.exit_code, [line for line in lines if not line.startswith("✓")]


def test_cache_dir_under_a_file_or_a_file_is_refused_first(
    spec_file: Path, tmp_path: Path, no_design: list[str]
) -> None:
    blocker = tmp_path / "plain.txt"
    blocker.write_text("x")
    for cache, words in ((blocker / "cache", "not writable"), (blocker, "is a file")):
        code, lines = _cli_build(spec_file, cache)
        assert code == 2 and len(lines) == 1 and lines[0].startswith("error: "), lines
        assert words in lines[0]
    assert no_design == []


@pytest.fixture
def mount_tmpfs(tmp_path: Path) -> Iterator[Callable[[str], Path]]:
    """Mount small tmpfs file systems (root only); unmounted afterwards."""
    mounted: list[Path] = []

    def mount(options: str) -> Path:
        where = tmp_path / f"fs{len(mounted)}"
        where.mkdir()
        proc = subprocess.run(
            ["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(where)],
            capture_output=True,
            check=False,
        )
        if proc.returncode:
            pytest.skip(f"cannot mount a tmpfs here (needs root): {proc.stderr.decode().strip()}")
        mounted.append(where)
        return where

    yield mount
    for where in mounted:
        subprocess.run(["umount", str(where)], check=False)


def test_read_only_cache_dir_is_refused_first(
    spec_file: Path, tmp_path: Path, no_design: list[str], mount_tmpfs: Callable[[str], Path]
) -> None:
    plain = tmp_path / "ro"
    plain.mkdir()
    plain.chmod(0o555)
    # chmod does not bind root; a read-only mount does
    target = plain if not os.access(plain, os.W_OK) else mount_tmpfs("ro,size=1m")
    code, lines = _cli_build(spec_file, target)
    plain.chmod(0o755)
    assert code == 2 and len(lines) == 1 and "not writable" in lines[0], lines
    assert no_design == []


def test_full_disk_is_one_line_and_leaves_no_temporary_file(
    spec_file: Path, mount_tmpfs: Callable[[str], Path]
) -> None:
    """A 64 KiB tmpfs takes the probe but not the ~140 KB file: one line, exit 2, no .tmp,
    in a subprocess so that a crash in HDF5 would count."""
    where = mount_tmpfs("size=64k")
    proc = subprocess.run(
        _build_command(spec_file, where),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 2, (proc.returncode, proc.stderr[-2000:])
    assert proc.stderr.strip().count("\n") == 0 and "No space left" in proc.stderr, proc.stderr
    assert list(where.iterdir()) == []


def test_stale_temporary_files_are_removed_live_ones_kept(spec_file: Path, tmp_path: Path) -> None:
    cache = tmp_path / "c"
    cache.mkdir()
    stale = cache / ".ti1-0123456789ab.h5.deadbeef.tmp"
    live = cache / ".ti1-0123456789ab.h5.livewrit.tmp"
    unrelated = cache / "notes.tmp"
    for path in (stale, live, unrelated):
        path.write_bytes(b"partial")
        os.utime(path, (time.time() - 3600, time.time() - 3600))
    fd = os.open(live, os.O_RDONLY)
    fcntl.flock(fd, fcntl.LOCK_EX)
    try:
        report = pipeline.build(spec_file, "robust", cache)
    finally:
        os.close(fd)
    names = sorted(p.name for p in cache.iterdir())
    assert names == sorted([live.name, unrelated.name, report.path.name])


def test_concurrent_builds_stay_correct(spec_file: Path, tmp_path: Path) -> None:
    """Two processes build the same file at once: both succeed, the file is intact."""
    cache = tmp_path / "c"
    args = _build_command(spec_file, cache)
    procs = [
        subprocess.Popen([*args, "--force"], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for _ in range(2)
    ]
    outs = [p.communicate(timeout=300) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], [e.decode()[-1000:] for _, e in outs]
    paths = {o.decode().strip().splitlines()[-1] for o, _ in outs}
    assert len(paths) == 1
    assert read_artifacts(paths.pop()).name == "ti1"
    assert [p.name for p in cache.iterdir() if p.suffix == ".tmp"] == []


def _expm_hold(Ts: float, axes: int) -> tuple[np.ndarray, np.ndarray]:
    """(A, B) = blocks of scipy.linalg.expm([[A_c, B_c], [0, 0]]·Ts) (Van Loan) for the
    continuous chain ṗ = v, v̇ = a, ȧ = u written out here, independently of the package."""
    eye, zero = np.eye(axes), np.zeros((axes, axes))
    A_c = np.block([[zero, eye, zero], [zero, zero, eye], [zero, zero, zero]])
    B_c = np.vstack([zero, zero, eye])
    M = np.block([[A_c, B_c], [np.zeros((axes, 4 * axes))]])
    E = scipy.linalg.expm(M * Ts)
    return E[: 3 * axes, : 3 * axes], E[: 3 * axes, 3 * axes :]


def test_zero_order_hold_is_the_matrix_exponential(model_of: Callable[[str], Model]) -> None:
    """The model's A, B (eq. 4.3) against scipy.linalg.expm of the continuous model, and the
    entries by hand: p⁺ = p + Ts v + Ts²/2 a + Ts³/6 u, v⁺ = v + Ts a + Ts²/2 u, a⁺ = a + Ts u."""
    from ccgmpc.design.model import triple_integrator

    for Ts in (0.02, 0.1, 0.37):
        for axes in (2, 3):
            A, B = triple_integrator(Ts, axes)
            A_ref, B_ref = _expm_hold(Ts, axes)
            assert np.allclose(A, A_ref, rtol=0, atol=1e-14)
            assert np.allclose(B, B_ref, rtol=0, atol=1e-14)
            p, v, a = (slice(k * axes, (k + 1) * axes) for k in range(3))
            by_hand = [(A[p, v], Ts), (A[v, a], Ts), (A[p, a], Ts**2 / 2)]
            by_hand += [(B[p], Ts**3 / 6), (B[v], Ts**2 / 2), (B[a], Ts)]
            for block, value in by_hand:
                assert np.allclose(block, value * np.eye(axes), rtol=0, atol=1e-15)
    model = model_of("phantom4pro")
    A_ref, B_ref = _expm_hold(model.Ts, 3)
    assert np.allclose(model.A, A_ref, rtol=0, atol=1e-14)
    assert np.allclose(model.B, B_ref, rtol=0, atol=1e-14)


def test_triple_integrator_file_checks_A_and_B_against_Ts(cache_file: Path, tmp_path: Path) -> None:
    """The phantom4pro build loads; a consistent change of Ts (model and spec facts) or one
    entry of A is refused because A no longer is the zero-order hold at Ts."""
    read_artifacts(cache_file)

    def new_ts(f: h5py.File) -> None:
        facts = json.loads(f["model"].attrs["spec_facts"])
        f["model"].attrs["spec_facts"] = json.dumps({**facts, "Ts": 0.2})
        f["model"].attrs["Ts"] = 0.2

    for i, edit in enumerate((new_ts, _set_entry("model/A", (0, 3)))):
        damaged = _variant(cache_file, tmp_path / f"ti{i}.h5", edit, reseal=True)
        with pytest.raises(CacheError, match="model/A does not match the stored spec and Ts"):
            read_artifacts(damaged)


def test_writer_killed_mid_write_leaves_a_temporary_file_the_next_build_removes(
    robust: Path, spec_file: Path, tmp_path: Path
) -> None:
    """SIGKILL a writer while it assembles the file: the final name never appears, its
    temporary file stays, and the next build in the directory removes it."""
    cache = tmp_path / "c"
    target = cache / robust.name
    code = textwrap.dedent(
        f"""
        import time
        from ccgmpc.offline import cache_writer
        from ccgmpc.data import hdf5
        from ccgmpc.data.reader import read_artifacts
        artifacts = read_artifacts({str(robust)!r})
        hdf5.write_record = lambda group, record: time.sleep(120)
        cache_writer.write_artifacts({str(target)!r}, artifacts)
        """
    )
    proc = subprocess.Popen([sys.executable, "-c", code])
    try:
        deadline = time.time() + 120
        while not list(cache.glob(".*.tmp")) and time.time() < deadline:
            time.sleep(0.05)
        time.sleep(0.2)
    finally:
        proc.kill()
        proc.wait()
    leftover = list(cache.glob(".*.tmp"))
    assert len(leftover) == 1 and not target.exists()
    time.sleep(0.01)
    report = pipeline.build(spec_file, "robust", cache)
    assert sorted(p.name for p in cache.iterdir()) == [report.path.name]
