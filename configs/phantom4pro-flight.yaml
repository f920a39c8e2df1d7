# DJI Phantom 4 Pro for flight on rotorpy: linear drag in the model, an onboard
# estimate of the external acceleration (wind) inside the guarantee, and a
# per-component residual D measured on rotorpy (docs/design.md, "Drag and the
# external-acceleration estimate").
#
# model.drag: K_d fitted by least squares of the mismatch d_v on −Ts·v_air
# (x, y, z in NED; rotor drag, induced inflow and parasitic drag).  With it the
# largest mismatch fell from 0.011 to 0.002 m and from 0.216 to 0.045 m/s.
#
# disturbance.estimate: |â|∞ ≤ 1.5 m/s² (saturated) and |Δâ|∞ ≤ 0.05 m/s² per
# tick (rate-limited).  The thrust ball is tightened to the ball of radius
# 8.89 m/s² centred at (0, 0, 7.67), which keeps e_a − â inside the true thrust
# ball for every such â (1.21 m/s² upward and 4.49 m/s² horizontal acceleration
# left at hover).  D is the residual of the error dynamics: the model's
# residual, the observer's error on p and v, and the step of â (0.05 ≤ 0.2 on a).
#
# D calibrated by `ccgmpc calibrate configs/phantom4pro-flight.yaml --residual
# --winds none --winds const:3,0,0 --seeds 0 --hovers 2` (docs/simulator.md): on the
# bundled missions in still air and 3 m/s wind the residual reached 0.0024 m,
# 0.0454 m/s, 0.168 m/s² per tick; D is that ×1.04, ×1.06, ×1.19.  A margin of 1.2
# (0.003, 0.055) still builds, but its region of attraction S_6 no longer holds the
# missions' start at rest (depth 1 > 1: the governor refuses to take off), nor does
# (0.0025, 0.05).  Not covered, as no robust design exists for them: gusts
# (sine:2,0.5: residual 0.117 m/s, the low-passed external acceleration moving
# 0.25 m/s² per tick), hover starts on the edge of S_J (0.40 m/s² on a_z), W > 1.64
# (W = 2 fails F ⊆ X by 0.073).
#
# Q weights position and velocity alike and N·n_horizons = 3·2: with the
# Phantom's Q and N = 4, n_horizons = 3 the robust sets are empty beyond j = 8
# (region of attraction X_12 empty); with these the build passes every claim.
#
# max_generators: 50 caps each tightened set Ŝ_j at 50 generators by merging nearly
# parallel ones (an inner approximation: the guarantee is kept, docs/design.md, "Order
# reduction").  Uncapped, D's nine generators per term make the terminal set and every
# S_j carry 168-180 generators and the tick at the edge of S_6 cost 15-30 ms; capped,
# 0.4-0.7 ms, and S_6's support function is at least 0.981 (median 0.993) of the uncapped
# one's over 200 random directions (`python scripts/compare_order.py`).  The price, on
# the linear model: the square takes 87.2 s instead of 86.8 s, the climb and traverse
# 192.4 s instead of 169.5 s (a cap of 80: 175.5 s).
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
  position_max: [20, 20, 20]   # m
  velocity_max: [10, 10, 6]    # m/s
  g: 9.8
model:
  drag: [0.478, 0.470, 0.975]  # 1/s, v̇ = a − K_d v
controller:
  Ts: 0.1
  N: 3
  n_horizons: 2
  Q: [100, 100, 100, 100, 100, 100, 10, 10, 10]
  R: [0.1, 0.1, 0.1]
  max_generators: 50
disturbance:
  box: {position: 0.0025, velocity: 0.048, acceleration: 0.2}  # per tick
  estimate: {bound: 1.5, rate: 0.05}                          # m/s², per axis
