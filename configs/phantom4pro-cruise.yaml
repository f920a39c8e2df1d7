# DJI Phantom 4 Pro cruising at 5 m/s on rotorpy: configs/phantom4pro-flight.yaml's vehicle,
# drag and residual D with a moving reference instead of the external-acceleration estimate
# (docs/design.md, "A reference with velocity").
#
# reference: the reference is an exact trajectory of this model with its jerk as
# feed-forward.  It keeps ‖v̄_xy‖ ≤ 5 m/s, |v̄_z| ≤ 1 m/s, a path acceleration of 0.5 m/s²
# horizontally and 0.3 m/s² vertically on top of the drag compensation K_d v̄ (so
# ‖ā_xy‖ ≤ 0.5 + 0.478·5 = 2.89 and |ā_z| ≤ 0.3 + 0.975·1 = 1.275 m/s²) and ‖j̄‖ ≤ 4 m/s³.
# The build tightens what the error may use by as much: V_e = box(5, 5, 5) m/s, the input
# ball to 13.71 − 4 = 9.71 m/s³ and the thrust ball to the ball of radius 7.56 m/s² centred
# at (0, 0, 6.40) (claims reference.input, reference.velocity, reference.thrust).
#
# No estimate: with |â|∞ ≤ 1.5 (phantom4pro-flight.yaml) on top of this reference no ball
# inside the thrust ball holds hover (Tmax/m = 13.09 m/s² against g + 1.275 + 1.5 vertically
# and 2.95 + 2.12 horizontally), so the build refuses that combination; a steady wind is
# then outside the certificate (its drag is outside D).
#
# Modes: robust.
system:
  kind: triple_integrator
  axes: 3
vehicle:
  mass: 1.375            # kg
  max_thrust: 18.0       # N, Tmax (eq. 4.5)
  rate_thrust: 3.0       # N, T̃ (eq. 4.9)
  max_rate: 2*pi         # rad/s, Ω
  position_max: [20, 20, 20]   # m (of the error e = x − x̄)
  velocity_max: [10, 10, 6]    # m/s (of the vehicle; the error gets what the reference leaves)
  g: 9.8
model:
  drag: [0.478, 0.470, 0.975]  # 1/s, v̇ = a − K_d v
controller:
  Ts: 0.1
  N: 3
  n_horizons: 2
  Q: [100, 100, 100, 100, 100, 100, 10, 10, 10]
  R: [0.1, 0.1, 0.1]
disturbance:
  box: {position: 0.002, velocity: 0.04, acceleration: 0.2}   # per tick
reference:
  speed: [5, 1]            # m/s: ‖v̄_xy‖, |v̄_z|
  acceleration: [0.5, 0.3] # m/s²: path acceleration, horizontal and vertical (drag on top)
  jerk: 4                  # m/s³: ‖j̄‖
