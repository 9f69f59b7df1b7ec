# A day's tugger runs on the demo layout: dock to the cross aisle and the main aisle.
map: demo-warehouse
trains:
  tugger3: tugger3.yaml
missions:
  - id: dock-to-cross-aisle
    train: tugger3
    start: [6.0, 4.0, 0.0]
    goal: [19.75, 19.5, 1.5708]
    options: {straight_train: true}
  - id: dock-east-run
    train: tugger3
    start: [6.0, 2.2, 0.0]
    goal: [33.0, 8.2, 0.0]
  - id: main-aisle-west
    train: tugger3
    start: [36.0, 8.2, 3.1416]
    goal: [8.0, 4.5, 3.1416]
defaults: {time_limit: 5, seed: 1}
