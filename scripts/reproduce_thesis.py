"""Reproduce the thesis' chapter 5 with ccgmpc: the entry point of :mod:`ccgmpc.studies`.

    python scripts/reproduce_thesis.py [--runs 40] [--seed 0] [--out docs] [--workers 2]

``--help`` lists every option; the studies live in ``ccgmpc/studies/``, one module each.
"""

from __future__ import annotations

from ccgmpc.studies.reproduce import main

if __name__ == "__main__":
    raise SystemExit(main())
