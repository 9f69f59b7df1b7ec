# Three passively steered (three-point, Nakamura) trailers: each is hitched at
# the front vehicle's axle and steers its wheels towards the trailer behind it.
name: threepoint3
tractor:
  kind: car
  min_turning_radius: 1.2
  front: 0.6
  rear: 0.2
  width: 0.6
trailers:
  - {hitch: three_point, link_length: 1.0, steering_gain: 0.5, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
  - {hitch: three_point, link_length: 1.0, steering_gain: 0.5, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
  - {hitch: three_point, link_length: 1.0, steering_gain: 0.5, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
