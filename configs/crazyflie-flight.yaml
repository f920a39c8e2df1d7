# rotorpy's Crazyflie for flight on rotorpy, the recipe of configs/phantom4pro-flight.yaml:
# linear drag in the model, an onboard estimate of the external acceleration inside the
# guarantee and a per-component residual D measured on rotorpy.  Flown with the inner loop
# on, its gains those of InnerGains.for_vehicle for the Crazyflie's rate loop (k_w = 200 s⁻¹)
# and motors (τ_m = 0.072 s): the thrust lead τ_m and a rate-derivative term that damps the
# rate loop to ζ = 0.35 (docs/simulator.md).  With the Phantom's gains, which the inner loop
# had for every vehicle before, it tumbled (roll/pitch rate 16.3 rad/s against Ω = 6.28,
# 295 of 300 ticks fell back), so D below was measured with --inner off (the tick's CTBR
# command held); the inner-loop flights stay well inside it (scripts/flight_guarantee.py
# --specs configs/crazyflie-flight.yaml --vehicle crazyflie: residual at most 0.0011 m,
# 0.011 m/s, 0.017 m/s² on the missions in still air and constant wind).
#
# model.drag: K_d fitted by least squares of the drag-free model's mismatch d_v on
# −Ts·v (v the tick's mean velocity; still air, the bundled missions and two hover
# flights at Ts = 0.1, --inner off): max |d_v| fell from (0.096, 0.100, 0.061) to
# (0.021, 0.023, 0.061) m/s.
#
# Ts = 0.2 s: at Ts = 0.1 the motors' lag (τ_m = 0.072 s: about τ_m·r_U = 0.98 m/s² of
# thrust acceleration behind a jerk at the rate bound) leaves a residual of up to 1.0 m/s²
# on a_z, and the ×1.2 box fails the drift claim (the disturbance moves the acceleration
# by up to 1.839 m/s² per step, the input moves it back by at most Ts·r_U = 1.356).  At
# Ts = 0.2 it passes; at this D, Q = 1000/100/10 or 100/100/10 fail −K F ⊆ U (margin
# −0.43, −0.11), Q = 1 on every state passes every claim.
#
# D and the estimate budget: the residual calibration of `ccgmpc calibrate --residual`
# (ccgmpc.sim.calibration, margin 1.2) on the bundled missions in still air and
# const:3,0,0, seed 0, no hover flights (calibrate draws hover starts in S_J about a 2 m
# hover, below the ground for this region), flown on rotorpy's crazyflie with --inner off
# and W = 1.5, δ = 0.05 under Dmax = 0.2 (`ccgmpc calibrate --residual --vehicle crazyflie
# --no-inner`; before it passed --vehicle and --no-inner on, calibrate flew the Phantom
# airframe with the inner loop).  Residual maxima 0.0037, 0.0036, 0.0106 m; 0.041, 0.039,
# 0.114 m/s; 0.31, 0.31, 0.91 m/s² per tick; the low-passed external acceleration moved
# 0.172 m/s² per tick, max |y| 0.887: D is ×1.2 (acceleration ×1.2 |d_a| + δ), δ = 0.2068,
# W = 1.065.  Checked by flying it, with the inner loop on and with --inner off: `ccgmpc
# fly configs/crazyflie-flight.yaml --mission configs/missions/square.yaml --sim rotorpy
# --vehicle crazyflie --wind const:3,0,0 --hold 100` (and climb_traverse, --wind none, the
# hover flights of scripts/flight_guarantee.py): guarantee HELD, outside_D_fraction 0, no X
# or U violation, goal held (docs/simulator.md).
#
# Modes: robust and thesis (thesis mode builds, NOT CERTIFIED: terminal.rpi).
# max_generators: 70 keeps S_J's support function at least 0.990 (median 0.997) of the
# uncapped one's and cuts the tick at its edge from 12.8 ms to 1.2 ms
# (`python scripts/compare_order.py --spec configs/crazyflie-flight.yaml --caps 70`).
system: {kind: triple_integrator, axes: 3}
vehicle:
  mass: 0.03
  max_thrust: 0.575
  rate_thrust: 0.06475
  max_rate: 2*pi
  position_max: [20, 20, 20]
  velocity_max: [10, 10, 6]
  g: 9.81
model:
  drag: [0.243, 0.242, 0.085]  # 1/s, v̇ = a − K_d v
controller:
  Ts: 0.2
  N: 3
  n_horizons: 2
  Q: [1, 1, 1, 1, 1, 1, 1, 1, 1]
  R: [0.1, 0.1, 0.1]
  max_generators: 70   # inner order reduction (docs/design.md, "Order reduction")
disturbance:
  box:
    position: [0.004409, 0.004302, 0.01268]   # m per tick
    velocity: [0.04884, 0.04731, 0.1365]      # m/s per tick
    acceleration: [0.5372, 0.5294, 1.244]     # m/s² per tick
  estimate: {bound: 1.065, rate: 0.2068}      # m/s², per axis
