"""Check the README's benchmark table against the JSON the benchmark wrote.

Usage::

    python scripts/check_readme.py [--readme README.md] [--json docs/bench/bench_step.json]
        [--rtol 0.01]

The table sits between ``<!-- bench_step:begin -->`` and ``<!-- bench_step:end -->``;
every data row is ``| label | `dotted.json.key` | value … |``.  The value is the first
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

BEGIN, END = "<!-- bench_step:begin -->", "<!-- bench_step:end -->"
NUMBER = re.compile(r"[-+]?\d+(?:\.\d+)?(?:e[-+]?\d+)?", re.IGNORECASE)
KEY = re.compile(r"`([^`]+)`")


def table_rows(readme: str) -> list[tuple[str, str, float]]:
    """(label, key, value) of every data row between the markers."""
    if BEGIN not in readme or END not in readme:
        raise ValueError(f"the README has no {BEGIN} … {END} table")
    body = readme.split(BEGIN, 1)[1].split(END, 1)[0]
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


def check(readme: str, report: dict[str, Any], rtol: float) -> list[str]:
    """One message per row whose value differs from the JSON by more than rtol."""
    problems = []
    for label, key, value in table_rows(readme):
        try:
            expected = lookup(report, key)
        except KeyError:
            problems.append(f"{label}: key {key} is not a number in the JSON")
            continue
        if abs(value - expected) > rtol * abs(expected):
            problems.append(f"{label}: README says {value:g}, the JSON {key} = {expected:g}")
    return problems


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--readme", type=Path, default=Path("README.md"))
    parser.add_argument("--json", type=Path, default=Path("docs/bench/bench_step.json"))
    parser.add_argument("--rtol", type=float, default=0.01)
    args = parser.parse_args()
    try:
        problems = check(args.readme.read_text(), json.loads(args.json.read_text()), args.rtol)
    except (OSError, ValueError) as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    for line in problems:
        print(line)
    sys.exit(1 if problems else 0)


if __name__ == "__main__":
    main()
