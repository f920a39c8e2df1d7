"""scripts/bench_scaling.py: --configs parsing and the sweep without qocogen or a compiler."""

from __future__ import annotations

import importlib.util
import json
import sys
import tempfile
from pathlib import Path
from types import ModuleType

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def bench() -> ModuleType:
    spec = importlib.util.spec_from_file_location(
        "bench_scaling", ROOT / "scripts" / "bench_scaling.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_configs_are_parsed_and_bad_ones_refused(
    bench: ModuleType, capsys: pytest.CaptureFixture[str]
) -> None:
    assert bench.parse_config("6:3") == (6, 3, None)
    assert bench.parse_config("4:3:40") == (4, 3, 40)
    assert bench.sweep_label((4, 3, None)) == "N/n_horizons"
    assert bench.sweep_label((4, 3, 10)) == "terms"
    assert bench.sweep_label((5, 2, None)) == "custom"
    for bad in ("4", "4:x", "0:3", "4:3:2:1"):
        with pytest.raises(SystemExit) as exit_info:
            bench.main(["--backend", "generated", "--configs", bad])
        assert exit_info.value.code == 2
        assert f"{bad!r} is not N:n_horizons or N:n_horizons:terms" in capsys.readouterr().err


def test_missing_qocogen_is_one_line(bench: ModuleType, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setitem(sys.modules, "qocogen", None)
    assert bench.codegen_missing() == "qocogen is not installed (pip install 'ccgmpc[codegen]')"


def test_missing_compiler_skips_the_generated_column(
    bench: ModuleType,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
    tmp_path: Path,
) -> None:
    """Both sweeps on N = 2, n_horizons = 1 with CC pointing nowhere (or without qocogen):
    one line says why, the
    portable step figures are there, and the cache the pipeline built (then deleted) holds
    the same largest problem as the direct compile + compact of the portable sweep."""
    monkeypatch.setenv("CC", "/nonexistent/cc")
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    out = tmp_path / "scaling.json"
    argv = ["--backend", "both", "--configs", "2:1", "--states", "6", "--json", str(out)]
    bench.main([str(ROOT / "configs" / "phantom4pro.yaml"), *argv])
    printed = capsys.readouterr().out
    from ccgmpc.offline.codegen import codegen_available

    why = codegen_available()  # without the [codegen] extra qocogen is named first
    assert why in ("the C compiler CC='/nonexistent/cc' is not found", bench.codegen_missing())
    line = f"generated backend skipped: {why}"
    assert printed.count(line) == 1
    assert "Traceback" not in printed

    result = json.loads(out.read_text())
    assert result["generated_skipped"] == line.split(": ", 1)[1]
    assert len(result["load_average_start"]) == len(result["load_average_end"]) == 3
    (direct,) = result["portable"]
    (rec,) = result["generated"]
    assert rec["index"] == direct["index"] == 2
    assert (rec["variables"], rec["rows"]) == (
        direct["compact"]["variables"],
        direct["compact"]["rows"],
    )
    assert rec["terminal_generators"] == direct["terminal_generators"]
    assert "generated" not in rec and rec["compile_seconds_sum"] is None
    assert rec["codegen"] == "" and rec["backend_note"] == "not built"
    assert rec["states"] == 6 and 1 <= rec["compared"] <= 6
    assert rec["portable"]["step_ms"]["n"] == rec["compared"]
    assert 0 < rec["portable"]["step_ms"]["p50"] <= rec["portable"]["step_ms"]["p99"]
    assert list(scratch.iterdir()) == []
