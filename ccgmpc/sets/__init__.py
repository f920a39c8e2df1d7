"""The set library: constrained convex generators (CCGs), their exact operations and queries."""

from ccgmpc.sets.ccg import CCG, sphere_directions

__all__ = ["CCG", "sphere_directions"]
