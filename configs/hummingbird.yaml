# rotorpy's hummingbird: mass and Tmax = 4 k_eta w_max^2 from its parameters,
# T~ = 0.22 m g, Omega = 2 pi and the limits in the Phantom spec's proportions.
system: {kind: triple_integrator, axes: 3}
vehicle:
  mass: 0.5
  max_thrust: 50.13
  rate_thrust: 1.079
  max_rate: 2*pi
  position_max: [20, 20, 20]
  velocity_max: [10, 10, 6]
  g: 9.81
controller:
  Ts: 0.1
  N: 4
  n_horizons: 3
  Q: [1000, 1000, 1000, 100, 100, 100, 10, 10, 10]
  R: [0.1, 0.1, 0.1]
disturbance:
  Dmax: 0.2
