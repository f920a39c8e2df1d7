# DJI Phantom 4 Pro, the thesis' vehicle (§4.2.1, public MATLAB parameters),
# with a disturbance bound for which a robust design exists.
#
# Dmax = 0.2: per step, D can push the acceleration by √3·Dmax = 0.35 m/s² in
# the (1, 1, 1) direction, while the jerk can pull it back by at most
# Ts·r_U = 0.1 · 3·2π/1.375 = 1.37 m/s².  A robust invariant set needs
# √3·Dmax < Ts·r_U with room left for the set (and K times it) to fit inside
# X and U; 0.2 uses about a quarter of the input authority.  The thesis'
# Dmax = 1 (thesis_phantom.yaml) violates √3·Dmax < Ts·r_U.
system:
  kind: triple_integrator
  axes: 3
vehicle:
  mass: 1.375            # kg
  max_thrust: 18.0       # N, Tmax (eq. 4.5)
  rate_thrust: 3.0       # N, T̃ (eq. 4.9)
  max_rate: 2*pi         # rad/s, Ω
  position_max: [20, 20, 20]   # m
  velocity_max: [10, 10, 6]    # m/s
  g: 9.8
controller:
  Ts: 0.1
  N: 4
  n_horizons: 3
  Q: [1000, 1000, 1000, 100, 100, 100, 10, 10, 10]
  R: [0.1, 0.1, 0.1]
disturbance:
  Dmax: 0.2              # m/s² per step on each acceleration axis (eq. 4.11)
