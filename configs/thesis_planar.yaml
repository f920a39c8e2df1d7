# The thesis' planar triple integrator: states (x, y, vx, vy, ax, ay),
# X = box(10, 10, 7, 7, 13, 13), U = ℓ2 ball of radius 10, D = unit box on the
# accelerations.  The acceleration box and the input radius are given directly,
# so no mass or thrust is needed.
#
# Modes: thesis only.  Dmax = 1 admits no robust design (D moves the acceleration
# by up to √2 m/s² per step, the input moves it back by Ts·r_U = 0.5 m/s²), so
# `ccgmpc build` in the default robust mode refuses in one line (exit 2); build
# with `--mode thesis`.  With Dmax 0.2 the robust mode builds.
system:
  kind: triple_integrator
  axes: 2
vehicle:
  position_max: [10, 10]
  velocity_max: [7, 7]
  acceleration_box: [13, 13]
  input_radius: 10.0
controller:
  Ts: 0.05
  N: 4
  n_horizons: 3
  Q: [1000, 1000, 100, 100, 10, 10]
  R: [0.1, 0.1]
disturbance:
  Dmax: 1.0
