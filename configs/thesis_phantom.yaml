# The thesis' 3-D configuration exactly (thesis §4.2.1 and §5).
#
# Dmax = 1 admits NO robust design: per step D can move the acceleration by
# √3·Dmax = 1.73 m/s² in the (1, 1, 1) direction, but the jerk can move it back
# by at most Ts·r_U = 0.1 · 3·2π/1.375 = 1.37 m/s², so the acceleration drifts
# without bound whatever the controller does.  Use it to reproduce the thesis
# (nominal guarantees only); phantom4pro.yaml is the robust variant.
#
# Modes: thesis only; the default robust mode refuses in one line (exit 2).
system:
  kind: triple_integrator
  axes: 3
vehicle:
  mass: 1.375
  max_thrust: 18.0
  rate_thrust: 3.0
  max_rate: 2*pi
  position_max: [20, 20, 20]
  velocity_max: [10, 10, 6]
  g: 9.8
controller:
  Ts: 0.1
  N: 4
  n_horizons: 3
  Q: [1000, 1000, 1000, 100, 100, 100, 10, 10, 10]
  R: [0.1, 0.1, 0.1]
disturbance:
  Dmax: 1.0
