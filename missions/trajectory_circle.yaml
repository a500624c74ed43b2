# Trajectory tracking (paper 4.6): a square's centre flies one lap of a circle of radius 0.8 m at
# 0.3 m/s, the formation rigid around it, then holds and lands.
type: trajectory
name: square follows a circle
fleet:
  - {id: cf1, start: [1.0, 1.0, 0.0]}
  - {id: cf2, start: [2.5, 1.0, 0.0]}
  - {id: cf3, start: [1.0, 2.5, 0.0]}
  - {id: cf4, start: [2.5, 2.5, 0.0]}
formation: {kind: square, spacing: 0.6}
timing: {first_hold: 5.0}
trajectory:
  path: circle              # circle | figure8 | waypoints
  center: [1.75, 1.75]
  radius: 0.8
  speed: 0.3                # m/s of the formation centre
  laps: 1
  hold: 5.0
