# Formation switching (paper 4.2, link 3): pentagon -> line -> pentagon, each held 10 s; every
# switch is a new assignment by the solver and must complete within the 3 s leg limit.
type: formation_switch
name: pentagon, line, pentagon
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
formation: {kind: pentagon, spacing: 1.0, center: [1.75, 1.75]}
timing: {first_hold: 10.0}
formation_switch:
  sequence:
    - {kind: line, spacing: 0.8, hold: 10.0}
    - {kind: pentagon, hold: 10.0}
