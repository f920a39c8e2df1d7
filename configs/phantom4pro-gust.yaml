# DJI Phantom 4 Pro for flight on rotorpy in gusts: configs/phantom4pro-flight.yaml with an
# estimate that follows a gust, and the larger residual D that this costs
# (docs/simulator.md, "Gusts").
#
# What changes against the flight config, and why:
#
# disturbance.estimate: gain 1 and rate δ = 0.2 m/s² per tick (was 0.3 and 0.05).  A
# 2 m/s gust at 0.5 Hz moves the drag it causes by up to about 0.3 m/s² per tick; the
# flight config's estimate, held to 0.05 per tick and low-passed, lags it, and the
# residual leaves D on almost every tick (velocity up to 2.4× D).  With gain 1 the
# estimate follows the last tick's measurement extrapolated one tick, y_k + (y_k − y_{k−1})
# (ccgmpc/flight/estimator.py): without that one-tick lead the velocity residual reached
# 0.058 of 0.06.  The gain is not part of the certificate (every gain keeps |â|∞ ≤ W and
# |Δâ|∞ ≤ δ); δ is, through box(δ) ⊆ D_a.
#
# disturbance.box: (0.003 m, 0.06 m/s, 0.25 m/s²) per tick.  The estimate's error lands on
# position and velocity, its step of up to δ on acceleration next to the tick's own thrust
# and rate lag d_a; the estimator shortens a step that would take d_a + Δâ out of D_a
# (the ticks that left D before were such ticks: a full step δ at a corner, the tick
# after a jump of the jerk).  The guarantee flights of docs/simulator.md ("Gusts": both
# missions and hover starts, 3 seeds, still air, const:3,0,0 and sine:2,0.5) measure the
# residual against this D; figures and commands there.
#
# controller.Q weights the acceleration error as much as position and velocity (100,
# was 10), and terminal_terms = 60 (k of the certified terminal set Ω_k; the default
# search stops at 40): with the flight config's Q, or with k = 40, F ⊆ X fails by
# 0.6-1 % of the thrust ball at this D.  The terminal set then carries 549 generators;
# max_generators caps the tightened sets as in the flight config.
#
# The price: the region of attraction is smaller, and the governor advances more
# slowly: the square takes 145 s on the linear model (the flight config: 87 s).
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
  Q: [100, 100, 100, 100, 100, 100, 100, 100, 100]
  R: [0.1, 0.1, 0.1]
  terminal_terms: 60
  max_generators: 50
disturbance:
  box: {position: 0.003, velocity: 0.06, acceleration: 0.25}   # per tick
  estimate: {bound: 1.5, rate: 0.2, gain: 1.0}                # m/s², per axis
