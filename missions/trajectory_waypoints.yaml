# Trajectory tracking (paper 4.6): a rhombus of four flies a closed waypoint polygon at 0.4 m/s.
type: trajectory
name: rhombus4 follows a polygon
fleet:
  - {id: cf1, start: [0.5, 0.5, 0.0]}
  - {id: cf2, start: [1.5, 0.5, 0.0]}
  - {id: cf3, start: [0.5, 1.5, 0.0]}
  - {id: cf4, start: [1.5, 1.5, 0.0]}
formation: {kind: rhombus4, spacing: 0.6}
timing: {first_hold: 5.0}
trajectory:
  path: waypoints
  waypoints: [[1.0, 1.0], [2.5, 1.0], [2.5, 2.5], [1.0, 2.5]]
  speed: 0.4
  hold: 5.0
