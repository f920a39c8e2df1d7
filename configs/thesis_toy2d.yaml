# The CZ-vs-CCG toy of thesis Fig. 5.7: an unstable 2-D system with
# a round input set, where a constrained zonotope (each ℓ2 ball read as a box)
# is visibly more conservative than the CCG.  No disturbance.
#
# Modes: thesis only.  With D = {0} the certified terminal set is the origin,
# which leaves the robust sets no room for solver error: the default robust
# mode refuses in one line (exit 2); build with `--mode thesis`.
system:
  kind: linear
  A: [[2, 1], [0, 2]]
  B: [[1, 0], [0, 1]]
  X: {box: {half_widths: 20}}
  U: {ball: {radius: 2}}
  D: none
  terminal: {ball: {radius: 0.001}}
controller:
  Ts: 1.0
  N: 4
  n_horizons: 1
  Q: [1, 1]
  R: [1, 1]
