"""The set library: constrained convex generators (CCGs), their exact operations and queries."""

from ccgmpc.sets.ccg import CCG, sphere_directions
from ccgmpc.sets.halfspace import HalfSpace

__all__ = ["CCG", "HalfSpace", "sphere_directions"]
