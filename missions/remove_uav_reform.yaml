# Removing a UAV (paper 4.3) and re-forming: six UAVs in a crescent; after 5 s cf4 lands and the
# other five re-form a crescent of five around the same centre (a new assignment), hold, land.
type: remove_uav
name: remove one UAV, the rest re-form
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
  - {id: cf6, start: [0.9, 2.6, 0.0]}
formation: {kind: crescent, spacing: 0.8, center: [1.75, 1.75]}
remove_uav:
  uav: cf4
  after: 5.0
  hold: 10.0
  formation: {kind: crescent}   # the formation of the remaining five (default: the same kind)
monitor: {on_removal: reform}
