"""Flight: the vehicle interface (estimate → x, jerk → CTBR), setpoints and waypoint missions.

Build-free like the runtime: nothing here imports cvxpy or the build pipeline.
"""
