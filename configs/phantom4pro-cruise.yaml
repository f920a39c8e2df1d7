# DJI Phantom 4 Pro cruising at 5 m/s on rotorpy: configs/phantom4pro-flight.yaml's vehicle
# and drag with a moving reference instead of the external-acceleration estimate
# (docs/design.md, "A reference with velocity").
#
# reference: the reference is an exact trajectory of this model with its jerk as
# feed-forward.  It keeps ‖v̄_xy‖ ≤ 5 m/s, |v̄_z| ≤ 1.5 m/s, a path acceleration of 1 m/s²
# horizontally and 0.5 m/s² vertically on top of the drag compensation K_d v̄, so the
# model's acceleration ā stays in the ellipsoid ‖(ā_xy/3.39, ā_z/1.9625)‖ ≤ 1 (3.39 =
# 1 + 0.478·5, 1.9625 = 0.5 + 0.975·1.5), and ‖j̄‖ ≤ 4.7 m/s³.  The build tightens what the
# error may use by as much: V_e = box(5, 5, 4.5) m/s, the input ball to 13.71 − 4.7 = 9.01
# m/s³ and the thrust ball to the ball of radius 8.13 m/s² centred at (0, 0, 6.88), 1.25
# m/s² upward and 4.33 m/s² sideways at hover (claims reference.input, reference.velocity,
# reference.thrust).  The budget is at the edge (ccgmpc build of variants): |v̄_z| ≤ 2 m/s
# builds only with 0.03 m/s² vertically and an X_6 margin of 0.008 (0.022 here); 1.75 m/s
# with 0.5, 1.5 m/s with 0.7 m/s² and 2 m/s with 0.3 leave X_6 empty (margins −0.03,
# −0.026, −0.034); 2.5 m/s fails F ⊆ X.  The climb and traverse reaches its goal on rotorpy
# in 18.8 s (scripts/compare_anchor.py; the budget before, |v̄_z| ≤ 1 m/s at 0.03 m/s² under
# the cylinder |ā_z| ≤ 1.005, ‖ā_xy‖ ≤ 3.39: 22.7 s).  The jerk sets the square's time
# (docs/flight.md, "Where the time goes"): 4 m/s³ plans it in 26.4 s, 4.7 m/s³ in 25.6 s.
# A jerk of 5 m/s³ drives the rotorpy residual out of D on 1.5 % of the square's ticks
# (ccgmpc fly of that build --sim rotorpy).
#
# disturbance.box: the residual measured on rotorpy at 5 m/s (ccgmpc fly --sim rotorpy on
# both bundled missions: at most 0.0029 m, 0.058 m/s and 0.094 m/s² per tick).
#
# No estimate: with |â|∞ ≤ 1.5 (phantom4pro-flight.yaml) on top of this reference no ball
# inside the thrust ball holds hover (ccgmpc build refuses: "the thrust ball (Tmax/m = 13.09
# m/s²) cannot hold hover under the reference's acceleration (a_h, a_v) = (3.39, 1.96) m/s²
# and the estimate bound W = 1.5"); a steady wind is then outside the certificate (its drag
# is outside D).
#
# max_generators: 80 caps each tightened set Ŝ_j at 80 generators (an inner
# approximation that keeps the guarantee, docs/design.md, "Order reduction"): uncapped the
# sets carried 135-153 generators and the tick at the edge of S_6 cost 21-23 ms; capped,
# 1.7-3.0 ms (measured on a quiet machine with the earlier budget ‖j̄‖ ≤ 4 m/s³); with this
# budget S_6 has 117 generators uncapped and 78 capped, its support function 1.000 of the
# uncapped one's in the script's sampled directions (`python scripts/compare_order.py
# --spec configs/phantom4pro-cruise.yaml --caps 80`).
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
  speed: [5, 1.5]          # m/s: ‖v̄_xy‖, |v̄_z|
  acceleration: [1.0, 0.5]  # m/s²: path acceleration, horizontal and vertical (drag on top)
  jerk: 4.7                 # m/s³: ‖j̄‖
