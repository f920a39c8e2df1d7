"""ccgmpc: robust MPC for quadrotors with sets and guarantees computed offline."""

from ccgmpc.sets import CCG

__all__ = ["CCG"]
__version__ = "0.1.0"
