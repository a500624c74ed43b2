# Swarm navigation (paper 4.1) in star formation: take off, form, hold 15 s, two landmarks
# with a 20 s hold each, back to the start point, hold 20 s, land. Defaults: docs/missions.md.
type: navigation
name: navigation in star formation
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
navigation:
  landmarks: [[2.3, 2.3], [1.2, 2.3]]
