# The benchmark train: a car-like tractor with three off-axle trailers, L = D.
name: tugger3
tractor:
  kind: car
  min_turning_radius: 1.2
  front: 0.6
  rear: 0.2
  width: 0.6
trailers:
  - {hitch: off_axle, hitch_offset: 0.5, link_length: 0.5, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
  - {hitch: off_axle, hitch_offset: 0.5, link_length: 0.5, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
  - {hitch: off_axle, hitch_offset: 0.5, link_length: 0.5, front: 0.3, rear: 0.35, width: 0.6, max_hitch_angle: 1.3}
