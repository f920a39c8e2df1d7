"""The thesis' chapter-5 studies, one module per study, computation apart from rendering.

Each study module has a ``compute`` function that returns a frozen result of
numbers (no figures, no text) and a ``render`` function that turns a result
into figures and a Markdown section of a :class:`~ccgmpc.studies.report.Report`:

1. :mod:`~ccgmpc.studies.tables`        Tables 5.1 and 5.2 (terminal sets, region of attraction);
2. :mod:`~ccgmpc.studies.conservatism`  CZ against CCG region of attraction (§5.3, Fig. 5.7/5.8);
3. :mod:`~ccgmpc.studies.algorithm3`    shrinking against solver error (§5.4);
4. :mod:`~ccgmpc.studies.regulator`     the MPC regulator in closed loop (§5.5, Fig. 5.11–5.13);
5. :mod:`~ccgmpc.studies.obstacles`     obstacles, Algorithm 4 (§5.6, Fig. 5.14–5.17);
6. :mod:`~ccgmpc.studies.timing`        build and solve times.

:mod:`~ccgmpc.studies.reproduce` runs them all and writes ``thesis-reproduction.md``
(``python scripts/reproduce_thesis.py``).
"""
