# Swarm rotation (paper 4.4) clockwise: a square turns -180 degrees in 8 s along a smooth arc
# (accelerating and braking within a_max), hold, land.
type: rotation
name: square turns half a turn clockwise
fleet:
  - {id: cf1, start: [1.0, 1.0, 0.0]}
  - {id: cf2, start: [2.5, 1.0, 0.0]}
  - {id: cf3, start: [1.0, 2.5, 0.0]}
  - {id: cf4, start: [2.5, 2.5, 0.0]}
formation: {kind: square, spacing: 1.0, center: [1.75, 1.75]}
timing: {first_hold: 3.0}
rotation: {point: [1.9, 1.75], angle: -180, duration: 8.0, mode: arc, hold: 3.0}
