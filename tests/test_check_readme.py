"""scripts/check_readme.py on a synthetic README/JSON pair, passing and failing."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "check_readme.py"

README = """# x

<!-- bench_step:begin -->
| figure | JSON key | value |
|---|---|---|
| step p50 | `step_ms.p50` | {p50} ms |
| speed-up | `speedup_vs_cvxpy_median` | 10.4× |
| max \\|Δu(0)\\| | `max_du0_vs_reference.polish` | {du} |
<!-- bench_step:end -->
"""
REPORT = {
    "step_ms": {"p50": 1.0291},
    "speedup_vs_cvxpy_median": 10.41,
    "max_du0_vs_reference": {"polish": 6.02e-11},
}


def _run(tmp_path: Path, readme: str, report: dict) -> subprocess.CompletedProcess[str]:
    (tmp_path / "README.md").write_text(readme)
    (tmp_path / "bench.json").write_text(json.dumps(report))
    return subprocess.run(
        [sys.executable, str(SCRIPT), "--readme", str(tmp_path / "README.md"),
         "--json", str(tmp_path / "bench.json")],
        capture_output=True, text=True, check=False,
    )  # fmt: skip


def test_matching_table_passes(tmp_path: Path) -> None:
    result = _run(tmp_path, README.format(p50="1.03", du="6.0e-11"), REPORT)
    assert result.returncode == 0, result.stdout + result.stderr


def test_stale_number_fails_naming_the_row(tmp_path: Path) -> None:
    result = _run(tmp_path, README.format(p50="0.51", du="6.0e-11"), REPORT)
    assert result.returncode == 1
    assert "step p50" in result.stdout and "1.0291" in result.stdout


def test_escaped_pipes_in_a_label_still_check_the_row(tmp_path: Path) -> None:
    result = _run(tmp_path, README.format(p50="1.03", du="9.0e-11"), REPORT)
    assert result.returncode == 1 and "Δu(0)" in result.stdout


def test_missing_key_and_missing_table(tmp_path: Path) -> None:
    result = _run(tmp_path, README.format(p50="1.03", du="6.0e-11"), {"step_ms": {}})
    assert result.returncode == 1 and "not a number" in result.stdout
    result = _run(tmp_path, "# no table\n", REPORT)
    assert result.returncode == 2 and "error:" in result.stderr


def test_a_table_that_names_its_json_is_checked_against_that_file(tmp_path: Path) -> None:
    second = """
<!-- bench_step:begin other.json -->
| figure | JSON key | value |
|---|---|---|
| generated p50 | `step_ms.p50` | {p50} ms |
<!-- bench_step:end -->
"""
    (tmp_path / "other.json").write_text(json.dumps({"step_ms": {"p50": 0.439}}))
    both = README.format(p50="1.03", du="6.0e-11") + second
    assert _run(tmp_path, both.format(p50="0.44"), REPORT).returncode == 0
    stale = _run(tmp_path, both.format(p50="0.39"), REPORT)
    assert stale.returncode == 1
    assert "other.json: generated p50" in stale.stdout and "0.439" in stale.stdout
