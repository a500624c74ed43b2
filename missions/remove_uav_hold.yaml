# Removing a UAV (paper 4.3): the swarm forms a pentagon and holds; after 5 s cf3 leaves (it
# lands where it is) and the other four keep their slots (leaderless: nobody depends on cf3),
# hold 10 s more and land.
type: remove_uav
name: remove one UAV, the rest hold
fleet:
  - {id: cf1, start: [0.9, 0.9, 0.0]}
  - {id: cf2, start: [1.75, 0.8, 0.0]}
  - {id: cf3, start: [2.6, 0.9, 0.0]}
  - {id: cf4, start: [0.8, 1.75, 0.0]}
  - {id: cf5, start: [2.7, 1.75, 0.0]}
formation: {kind: pentagon, spacing: 1.0, center: [1.75, 1.75]}
remove_uav:
  uav: cf3                  # omit to remove whichever UAV the monitor detects at run time
  after: 5.0                # s of formation hold before it leaves
  hold: 10.0                # s the others hold afterwards
monitor: {on_removal: hold}
