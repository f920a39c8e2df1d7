# Climb from 4 m to 10 m while moving out, traverse 30 m, descend to 5 m (ENU: z is altitude).
# With configs/phantom4pro.yaml the geofence is certified: the region of attraction lets the
# vehicle sag at most 3.52 m below and rise 2.23 m above the setpoint, 3.74 m sideways.
frame: enu
geofence: {min: [-6, -6, 0], max: [46, 6, 14]}
start: [0, 0, 4]
waypoints:
  - {position: [5, 0, 10]}
  - {position: [35, 0, 10]}
  - {position: [40, 0, 5]}
max_speed: 5.0
max_ticks: 3000
