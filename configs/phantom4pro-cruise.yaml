# DJI Phantom 4 Pro cruising at 5 m/s on rotorpy: configs/phantom4pro-flight.yaml's vehicle
# and drag with a moving reference instead of the external-acceleration estimate
# (docs/design.md, "A reference with velocity").
#
# reference: the reference is an exact trajectory of this model with its jerk as
# feed-forward.  It keeps ‖v̄_xy‖ ≤ 5 m/s, |v̄_z| ≤ 1 m/s, a path acceleration of 1 m/s²
# horizontally and 0.1 m/s² vertically on top of the drag compensation K_d v̄ (so
# ‖ā_xy‖ ≤ 1 + 0.478·5 = 3.39 and |ā_z| ≤ 0.1 + 0.975·1 = 1.075 m/s²) and ‖j̄‖ ≤ 4 m/s³.
# The build tightens what the error may use by as much: V_e = box(5, 5, 5) m/s, the input
# ball to 13.71 − 4 = 9.71 m/s³ and the thrust ball to the ball of radius 6.88 m/s² centred
# at (0, 0, 5.72), 1.16 m/s² upward and 3.83 m/s² sideways at hover (claims
# reference.input, reference.velocity, reference.thrust).  The budget is at the edge: a path
# acceleration of 2 m/s² (F ⊆ X fails) or a jerk of 6 m/s³ (X_6 empty) has no robust design.
#
# disturbance.box: the residual measured on rotorpy at 5 m/s (ccgmpc fly --sim rotorpy on
# both bundled missions: at most 0.0027 m, 0.053 m/s and 0.07 m/s² per tick), with room.
#
# No estimate: with |â|∞ ≤ 1.5 (phantom4pro-flight.yaml) on top of this reference no ball
# inside the thrust ball holds hover (Tmax/m = 13.09 m/s² against g + 1.075 + 1.5 vertically
# and 3.46 + 2.12 horizontally), so the build refuses that combination; a steady wind is
# then outside the certificate (its drag is outside D).
#
# max_generators: 80 caps each tightened set Ŝ_j at 80 generators (an inner
# approximation that keeps the guarantee, docs/design.md, "Order reduction"): uncapped the
# sets carry 135-153 generators and the tick at the edge of S_6 cost 21-23 ms; capped,
# 1.7-3.0 ms, with S_6's support function at least 0.998 of the uncapped one's
# (`python scripts/compare_order.py --spec configs/phantom4pro-cruise.yaml`).
#
# Modes: robust and thesis (thesis mode builds, NOT CERTIFIED: terminal.rpi).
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
  max_generators: 80
disturbance:
  box: {position: 0.003, velocity: 0.06, acceleration: 0.1}   # per tick
reference:
  speed: [5, 1]            # m/s: ‖v̄_xy‖, |v̄_z|
  acceleration: [1.0, 0.1] # m/s²: path acceleration, horizontal and vertical (drag on top)
  jerk: 4                  # m/s³: ‖j̄‖
