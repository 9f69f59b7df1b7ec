# A milk run on demo-warehouse: from the supermarket to five line-side stations and back.
# Each stop stands one vehicle at its station (the tractor, or trailer 1, 2, 3).
map: demo-warehouse
train: tugger3.yaml
start: supermarket
return_to_start: true
order: given          # or optimise: the shortest order by the train-aware matrix
align_tolerance: 0.1  # m, the aligned vehicle's centre from the station
stops:
  - {station: line-1, align: 1, dwell_s: 30, actions: [drop, pick]}
  - {station: line-2, align: 2, dwell_s: 30, actions: [drop, pick]}
  - {station: line-3, align: 3, dwell_s: 30, actions: [drop]}
  - {station: line-4, align: tractor, dwell_s: 45, actions: [pick]}
  - {station: line-5, align: 2, dwell_s: 30, actions: [drop, pick]}
options: {seed: 1, time_limit: 10}
