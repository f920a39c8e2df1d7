"""Check the README's benchmark table against the JSON the benchmark wrote.

Usage::

    python scripts/check_readme.py [--readme README.md] [--json docs/bench/bench_step.json]
        [--rtol 0.01]

A table sits between ``<!-- bench_step:begin -->`` and ``<!-- bench_step:end -->``
and is checked against ``--json``; ``<!-- bench_step:begin PATH -->`` names its own
JSON instead (PATH relative to the README).  Every data row is
``| label | `dotted.json.key` | value … |``.  The value is the first
number in the third cell (units and ``×`` are ignored) and must equal the JSON
value at the key within the relative tolerance ``rtol`` (default 1 %: the README
rounds to 2–3 significant digits, so only rounding may differ).  Exit status 0
when every row matches, 1 otherwise (one line per mismatch), 2 for unusable input.
"""

from __future__ import annotations

import argparse
import json
import re
import sys
from pathlib import Path
from typing import Any

BEGIN = re.compile(r"<!-- bench_step:begin(?:\s+(\S+))?\s*-->")
END = "<!-- bench_step:end -->"
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", re.IGNORECASE)
KEY = re.compile(r"`([^`]+)`")


def tables(readme: str) -> list[tuple[str | None, str]]:
    """(JSON path named by the marker or None, body) of every marked table."""
    found = []
    for match in BEGIN.finditer(readme):
        rest = readme[match.end() :]
        if END not in rest:
            raise ValueError(f"the table opened by {match.group(0)} has no {END}")
        found.append((match.group(1), rest.split(END, 1)[0]))
    if not found:
        raise ValueError(f"the README has no <!-- bench_step:begin --> … {END} table")
    return found


def table_rows(body: str) -> list[tuple[str, str, float]]:
    """(label, key, value) of every data row of one table body."""
    rows = []
    for line in body.splitlines():
        cells = [c.strip() for c in re.split(r"(?<!\\)\|", line.strip().strip("|"))]
        if len(cells) < 3 or not KEY.search(cells[1]):
            continue
        key = KEY.search(cells[1]).group(1)  # type: ignore[union-attr]
        number = NUMBER.search(cells[2].replace("·10", "e").replace("−", "-"))
        if number is None:
            raise ValueError(f"row {cells[0]!r}: no number in {cells[2]!r}")
        rows.append((cells[0], key, float(number.group(0))))
    return rows


def lookup(data: Any, key: str) -> float:
    """The number at a dotted key path."""
    for part in key.split("."):
        if not isinstance(data, dict) or part not in data:
            raise KeyError(key)
        data = data[part]
    if not isinstance(data, int | float) or isinstance(data, bool):
        raise KeyError(key)
    return float(data)


def check(rows: list[tuple[str, str, float]], report: dict[str, Any], rtol: float) -> list[str]:
    """One message per row whose value differs from the JSON by more than rtol."""
    problems = []
    for label, key, value in rows:
        try:
            expected = lookup(report, key)
        except KeyError:
            problems.append(f"{label}: key {key} is not a number in the JSON")
            continue
        if abs(value - expected) > rtol * abs(expected):
            problems.append(f"{label}: README says {value:g}, the JSON {key} = {expected:g}")
    return problems


def check_all(readme: Path, default_json: Path, rtol: float) -> list[str]:
    """The messages of every marked table of ``readme``, each against its JSON."""
    problems = []
    for path, body in tables(readme.read_text()):
        source = default_json if path is None else readme.parent / path
        report = json.loads(source.read_text())
        problems += [f"{source}: {line}" for line in check(table_rows(body), report, rtol)]
    return problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--readme", type=Path, default=Path("README.md"))
    parser.add_argument("--json", type=Path, default=Path("docs/bench/bench_step.json"))
    parser.add_argument("--rtol", type=float, default=0.01)
    args = parser.parse_args()
    try:
        problems = check_all(args.readme, args.json, args.rtol)
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    for line in problems:
        print(line)
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
