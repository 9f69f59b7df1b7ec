# The paper's direct-hooked chain: six on-axle links of 1 m (Fig. 8(d), Fig. 9).
name: onaxle6
tractor: {kind: differential, front: 0.4, rear: 0.4, width: 0.5}
trailers:
  - {hitch: on_axle, link_length: 1.0, front: 0.3, rear: 0.3, width: 0.5}
  - {hitch: on_axle, link_length: 1.0, front: 0.3, rear: 0.3, width: 0.5}
  - {hitch: on_axle, link_length: 1.0, front: 0.3, rear: 0.3, width: 0.5}
  - {hitch: on_axle, link_length: 1.0, front: 0.3, rear: 0.3, width: 0.5}
  - {hitch: on_axle, link_length: 1.0, front: 0.3, rear: 0.3, width: 0.5}
  - {hitch: on_axle, link_length: 1.0, front: 0.3, rear: 0.3, width: 0.5}
