# Adding a UAV: four UAVs fly a square; after 5 s of hold cf5 takes off from its pad and the
# swarm re-forms as a pentagon of five (new assignment over all five), holds 10 s and lands.
type: add_uav
name: a fifth UAV joins the square
fleet:
  - {id: cf1, start: [1.0, 1.0, 0.0]}
  - {id: cf2, start: [2.5, 1.0, 0.0]}
  - {id: cf3, start: [1.0, 2.5, 0.0]}
  - {id: cf4, start: [2.5, 2.5, 0.0]}
formation: {kind: square, spacing: 1.0, center: [1.75, 1.75]}
add_uav:
  id: cf5
  start: [3.1, 0.4, 0.0]    # on the ground, out of the way, until it joins
  after: 5.0
  hold: 10.0
  formation: {kind: pentagon}
