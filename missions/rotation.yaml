# Swarm rotation (paper 4.4, the example x = 3 s, y = 5 s, 90 degrees): form, hold 3 s, go to
# the intermediate point, hold 3 s, turn 90 degrees counter-clockwise about the formation's
# centroid in 5 s in 1-degree steps (paper Table 5), hold 3 s, land.
type: rotation
name: pentagon turns 90 degrees
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
formation: {kind: pentagon, spacing: 1.0, center: [1.75, 1.5]}
timing: {first_hold: 3.0}
rotation:
  point: [1.75, 1.9]        # intermediate point: where the formation centre turns
  angle: 90                 # degrees, counter-clockwise positive
  duration: 5.0             # s
  mode: steps               # steps (1 degree each, constant rate) | arc (smooth start and stop)
  hold: 3.0
