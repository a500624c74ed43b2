# Formation switching (paper 4.2, link 4): square -> rhombus of four -> square.
type: formation_switch
name: square, rhombus4, square
fleet:
  - {id: cf1, start: [1.0, 1.0, 0.0]}
  - {id: cf2, start: [2.5, 1.0, 0.0]}
  - {id: cf3, start: [1.0, 2.5, 0.0]}
  - {id: cf4, start: [2.5, 2.5, 0.0]}
formation: {kind: square, spacing: 1.0}
timing: {first_hold: 10.0}
formation_switch:
  sequence:
    - {kind: rhombus4, hold: 10.0}
    - {kind: square, hold: 10.0}
