# A fleet with a milk run: the tour stands at line-1 for a minute while a mission drives
# west along the same aisle. Conflicts in time count the tour's dwells.
map: demo-warehouse
trains:
  tugger3: tugger3.yaml
missions:
  - id: aisle-west
    train: tugger3
    start: [36.0, 7.5, 3.1416]
    goal: [14.0, 7.5, 3.1416]
    depart_at: 30
tours:
  - id: line-1-run
    train: tugger3
    start: supermarket
    return_to_start: false
    stops:
      - {station: line-1, align: 1, dwell_s: 60, actions: [drop]}
defaults: {time_limit: 5, seed: 1}
