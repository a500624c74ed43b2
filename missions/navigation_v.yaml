# Swarm navigation (paper 4.1) in v formation: take off, form, hold 15 s, two landmarks
# with a 20 s hold each, back to the start point, hold 20 s, land. Defaults: docs/missions.md.
type: navigation
name: navigation in v formation
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
formation: {kind: v, spacing: 0.7, center: [1.75, 1.75]}
navigation:
  landmarks: [[2.3, 2.3], [1.2, 2.3]]
