# A 20 m square at 2 m altitude (ENU: x east, y north, z up), back to the start.
# The geofence starts at the ground; with configs/phantom4pro.yaml it is certified sideways
# but not vertically: the region of attraction allows 3.52 m of sag below the setpoint.
frame: enu
geofence: {min: [-6, -6, 0], max: [26, 26, 8]}
waypoints:
  - {position: [0, 0, 2]}
  - {position: [20, 0, 2], yaw: 0}
  - {position: [20, 20, 2], yaw: 1.5707963}
  - {position: [0, 20, 2], yaw: 3.1415927}
  - {position: [0, 0, 2], yaw: -1.5707963}
max_speed: 5.0
max_ticks: 3000
