"""Simulation: closed loops on plants, and Monte Carlo campaigns over them."""
