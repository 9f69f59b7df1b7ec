# A mixed train: an off-axle cart (L = D, tracks the tractor exactly), an
# on-axle cart, then a three-point steered cart at the back.
name: mixed3
tractor:
  kind: car
  min_turning_radius: 1.2
  front: 0.6
  rear: 0.2
  width: 0.6
trailers:
  - {hitch: off_axle, hitch_offset: 0.5, link_length: 0.5, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
  - {hitch: on_axle, link_length: 1.0, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
  - {hitch: three_point, link_length: 1.0, steering_gain: 0.4, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
