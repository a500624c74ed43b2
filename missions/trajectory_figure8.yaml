# Trajectory tracking (paper 4.6): a triangle's centre flies a figure-eight (half extents 1.0 x
# 0.6 m) at 0.3 m/s.
type: trajectory
name: triangle follows a figure-eight
fleet:
  - {id: cf1, start: [1.0, 1.0, 0.0]}
  - {id: cf2, start: [2.5, 1.0, 0.0]}
  - {id: cf3, start: [1.75, 2.5, 0.0]}
formation: {kind: triangle, spacing: 0.6}
timing: {first_hold: 5.0}
trajectory: {path: figure8, center: [1.75, 1.75], size: [1.0, 0.6], speed: 0.3, hold: 5.0}
