# Swarm division and unification (paper 4.5, link 7): a rhombus of eight splits into two
# rhombi of four, which merge back into the rhombus of eight.
type: split_merge
name: rhombus8 into two rhombus4 and back
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
  - {id: cf6, start: [0.9, 2.6, 0.0]}
  - {id: cf7, start: [1.75, 2.7, 0.0]}
  - {id: cf8, start: [2.6, 2.6, 0.0]}
formation: {kind: rhombus8, spacing: 0.6, center: [1.75, 1.75]}
timing: {first_hold: 5.0}
split_merge:
  groups:
    - {kind: rhombus4, n: 4, spacing: 0.6, point: [1.75, 0.9]}
    - {kind: rhombus4, n: 4, spacing: 0.6, point: [1.75, 2.6]}
  hold: 5.0
