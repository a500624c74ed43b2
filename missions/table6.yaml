# The paper's Table 6 scenario: swarm navigation in pentagon formation, spacing 0.8 m, altitude
# 1 m, UAVs at 5 m/s (the paper's constant-speed model), starts on the diagonal (0.5, 0.5) ...
# (2.5, 2.5). Departure within 3 s, 20 s in formation, 30 s to move to the next point, landing
# 5 s. (The table says 3 UAVs but lists five starts; a pentagon takes five.)
type: navigation
name: paper Table 6 scenario
limits: {model: constant, v_max: 5.0}
fleet:
  - {id: uav1, start: [0.5, 0.5, 0.0]}
  - {id: uav2, start: [1.0, 1.0, 0.0]}
  - {id: uav3, start: [1.5, 1.5, 0.0]}
  - {id: uav4, start: [2.0, 2.0, 0.0]}
  - {id: uav5, start: [2.5, 2.5, 0.0]}
formation: {kind: pentagon, spacing: 0.8, altitude: 1.0}
timing: {takeoff: 3.0, first_hold: 20.0, hold: 20.0, leg: 30.0, landing: 5.0}
navigation:
  landmarks: [[2.5, 2.5], [1.0, 2.5]]
