"""The online runtime: read a cache file and compute one input per tick.

Imports only the set layer (:mod:`ccgmpc.sets`) and the data layer
(:mod:`ccgmpc.data`); never cvxpy or build-side code.
"""

from ccgmpc.runtime.controller import Controller, StepResult

__all__ = ["Controller", "StepResult"]
