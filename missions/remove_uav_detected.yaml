# Removing a UAV "when detected" (paper 4.3, Table 2): no removal is planned; in the simulator a
# person carries cf3 away after 12 s (a jump larger than monitor.cp), the monitor marks it
# removed and the others hold their slots.
type: remove_uav
name: removal detected at run time
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
formation: {kind: pentagon, spacing: 1.0, center: [1.75, 1.75]}
remove_uav: {after: 10.0, hold: 10.0}
monitor: {cp: 0.5, on_removal: hold}
faults:
  - {at: 12.0, uav: cf3, kind: carry_away, to: [3.2, 0.3, 0.0]}
