# Swarm navigation (paper 4.1) in pentagon formation: take off, form the pentagon, hold 15 s,
# visit two landmarks (hold 20 s at each), return to the start point, hold 20 s, land.
# Every key below except `type`, `fleet`, `formation` and `navigation` has a default; the values
# written here are the defaults (the competition's arena and the paper's timing).
type: navigation
name: navigation in pentagon formation
description: five Crazyflies visit two landmarks and come back (paper section 4.1)

arena:                      # flight volume, metres; origin at a corner of the 3.5 x 3.5 x 2 m cage
  x: [0.0, 3.5]
  y: [0.0, 3.5]
  z: [0.0, 2.0]

limits:
  model: trapezoid          # trapezoid (v_max and a_max) | constant (the paper's constant speed)
  v_max: 1.0                # m/s
  a_max: 1.0                # m/s^2
  safety: 0.3               # m: closest two UAVs may come
  endurance: 420.0          # s of flight per battery

fleet:                      # ids and start positions [x, y, z] (z = 0: on the ground)
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}

formation:
  kind: pentagon            # triangle square pentagon v crescent star rhombus4 rhombus8 line
  spacing: 1.0              # m between neighbours
  altitude: 1.0             # m
  center: [1.75, 1.75]      # the start point (default: centroid of the starts, kept in the arena)
  yaw: 0                    # degrees, counter-clockwise

timing:                     # the jury's limits and holds, seconds
  takeoff: 3.0              # limit of the vertical climb
  first_hold: 15.0          # hold once formed
  hold: 20.0                # hold at each landmark and back at the start
  leg: 3.0                  # limit of every transition (forming, each leg, the return)
  landing: 5.0              # limit of the landing

navigation:
  landmarks:                # formation centre [x, y] (or [x, y, altitude]) of each landmark
    - [2.3, 2.3]
    - [1.2, 2.3]
  return: true              # come back to formation.center before landing

solver:
  name: auto                # auto | fca-sa | bottleneck | hungarian | lexicographic
  seed: 0
  options: {}               # FCA-SA options: t0, tf, cooling, iters, stall, focus, tie_weight

monitor:                    # run-time removal detection and correction
  cp: 0.5                   # m: jump of x or y between two samples that marks a removal
  sm: 0.3                   # m: deviation from the reference that is corrected
  telemetry_timeout: 1.0    # s without telemetry: removed
  deviation_time: 2.0       # s beyond sm: removed
  on_removal: hold          # hold (the rest keep their slots) | reform (re-form for n - 1)

faults: []                  # simulator fault hooks, e.g. {at: 30, uav: cf3, kind: carry_away, to: [3.2, 0.3, 0]}
