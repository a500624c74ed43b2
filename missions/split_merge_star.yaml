# Swarm division and unification (paper 4.5): ten UAVs in a star split along the M axis (the
# five lowest along it go together) into a V and a pentagon at their intermediate points, hold,
# merge back into the star at the arena centre, hold, land.
type: split_merge
name: star splits into V and pentagon and merges back
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
  - {id: cf6, start: [0.9, 2.6, 0.0]}
  - {id: cf7, start: [1.75, 2.7, 0.0]}
  - {id: cf8, start: [2.6, 2.6, 0.0]}
  - {id: cf9, start: [1.3, 1.3, 0.0]}
  - {id: cf10, start: [2.2, 2.2, 0.0]}
formation: {kind: star, spacing: 0.6, center: [1.75, 1.75]}
timing: {first_hold: 5.0}
split_merge:
  axis: 0                   # degrees: the M axis (default: from groups[0].point to groups[1].point)
  groups:
    - {kind: v, n: 5, spacing: 0.6, point: [0.85, 1.75]}
    - {kind: pentagon, n: 5, spacing: 0.6, point: [2.65, 1.75]}
  merged: {kind: star}      # default: the first formation, at its centre
  hold: 5.0
