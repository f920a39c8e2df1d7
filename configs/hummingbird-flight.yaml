# rotorpy's Hummingbird for flight on rotorpy, the recipe of configs/phantom4pro-flight.yaml:
# linear drag in the model, an onboard estimate of the external acceleration inside the
# guarantee and a per-component residual D measured on rotorpy.  rotorpy's Hummingbird
# has a 1 s rate loop (k_w = 1 s⁻¹); at Ts = 0.1 it does not fly the missions (`ccgmpc fly
# configs/hummingbird.yaml --mission configs/missions/square.yaml --sim rotorpy --vehicle
# hummingbird`: 2993 of 3000 ticks fall back), so this build runs at Ts = 0.4 s with
# N·n_horizons = 2·1.
#
# model.drag: K_d fitted by least squares of the drag-free model's mismatch d_v on
# −Ts·v (v the tick's mean velocity; the bundled missions in still air at Ts = 0.2, inner
# loop on): max |d_v| fell from (0.574, 0.619, 0.462) to (0.160, 0.275, 0.224) m/s.
#
# Ts, N, n_horizons: at Ts = 0.2 (N·n_horizons = 3·2, Q = 1) the residual reached 2.05 m/s²
# and the ×1.2 box fails the drift claim (the disturbance moves the acceleration by up to
# 4.711 m/s² per step, the input moves it back by at most Ts·r_U = 2.712).  At Ts = 0.4
# and this D the robust backward step fails with N·n_horizons = 3·2 or 6·1 (D does not fit
# inside S), and with R = 0.01; Q = 100/100/10 fails −K F ⊆ U (margin −0.55), R = 10
# F ⊆ X (margin −0.28); N·n_horizons = 2·1 (and 3·1) passes every claim.
#
# D and the estimate budget: the residual calibration of `ccgmpc calibrate --residual`
# (ccgmpc.sim.calibration, margin 1.2) on the bundled missions in still air and
# const:3,0,0, seed 0, no hover flights (hover starts drawn in S_J lie below the ground),
# flown on rotorpy's hummingbird with the inner loop, W = 1.5, δ = 0.05, Ts = 0.4 and
# N·n_horizons = 3·2 under Dmax = 0.2.  `ccgmpc calibrate --residual` itself flies the
# Phantom airframe whatever --vehicle says, so it does not reproduce these figures.
# Residual maxima 0.072, 0.036, 0.090 m; 0.41, 0.19, 0.41 m/s; 1.62, 0.48, 0.44 m/s² per
# tick (1.62 on x: the square in 3 m/s wind); the low-passed external acceleration moved
# 0.390 m/s² per tick, max |y| 2.62: D is ×1.2 (acceleration ×1.2 |d_a| + δ), δ = 0.4685,
# W = 3.144.  Checked by flying it: `ccgmpc fly configs/hummingbird-flight.yaml --mission
# configs/missions/square.yaml --sim rotorpy --vehicle hummingbird --wind const:3,0,0
# --hold 100` (and climb_traverse, and --wind none): guarantee HELD, outside_D_fraction 0,
# no X or U violation, goal held (docs/simulator.md).
#
# Modes: robust and thesis (thesis mode builds, NOT CERTIFIED: terminal.rpi).
# max_generators: 40 keeps S_J's support function at least 0.992 (median 0.997) of the
# uncapped one's and cuts the tick at its edge from 4.5 ms to 0.9 ms
# (`python scripts/compare_order.py --spec configs/hummingbird-flight.yaml --caps 40`).
system: {kind: triple_integrator, axes: 3}
vehicle:
  mass: 0.5
  max_thrust: 50.13
  rate_thrust: 1.079
  max_rate: 2*pi
  position_max: [20, 20, 20]
  velocity_max: [10, 10, 6]
  g: 9.81
model:
  drag: [0.491, 0.503, 0.999]  # 1/s, v̇ = a − K_d v
controller:
  Ts: 0.4
  N: 2
  n_horizons: 1
  Q: [1, 1, 1, 1, 1, 1, 1, 1, 1]
  R: [0.1, 0.1, 0.1]
  max_generators: 40   # inner order reduction (docs/design.md, "Order reduction")
disturbance:
  box:
    position: [0.08633, 0.04307, 0.1077]      # m per tick
    velocity: [0.4908, 0.2252, 0.4927]        # m/s per tick
    acceleration: [2.351, 0.9795, 0.9389]     # m/s² per tick
  estimate: {bound: 3.144, rate: 0.4685}      # m/s², per axis
