# Take off from 1 m, climb to 8 m while moving out, traverse 30 m, descend to 3 m (ENU).
frame: enu
geofence: {min: [-6, -6, 0.3], max: [46, 6, 14]}
start: [0, 0, 1]
waypoints:
  - {position: [5, 0, 8]}
  - {position: [35, 0, 8]}
  - {position: [40, 0, 3]}
max_speed: 5.0
max_ticks: 3000
