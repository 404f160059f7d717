# RedLight (AutoCastSim's red-light violation, re-created in 2D; docs/design.md, "Scenarios").
# Right-hand traffic; a four-way junction whose corner blocks are buildings (roads 14 m wide,
# 3 m sidewalks). The ego drives north through on green in the inner lane (x = 1.75). A row
# of trucks is stopped in the lane beside it (x = 5.25) at the stop line, every ~10 m
# (8 m trucks, ~2 m gaps). A red-light runner comes from the east in the inner westbound lane
# (y = 1.75), paced to reach the ego's path within ±0.8 s of the ego: the trucks and the
# south-east building hide it from the ego until about a second before. The truck nearest the
# junction (static, communicates second) and a car waiting at the red on the east arm (third)
# both see the runner earlier. A trailing car follows the ego, an oncoming car drives south.
# Communicating order: ego, lead truck, waiting car, runner, trailing, queued trucks, oncoming.
# Calibration (RESULTS.md "Calibration"): every mobile car changes speed every 1.5 s and the
# runner is paced within ±0.8 s of the ego, so keeping speed no longer replays the
# collision-free ground truth (on the first calibration, with 3 s knots and ±1.2 s, keeping
# speed collided on 1.1 % of the ego's instances, against MATE's 4.1 %).
name: red_light
description: Ego through a green, a red-light runner hidden behind a row of stopped trucks.
seed: 0
# The held-out evaluation suite of `coordinator eval`: seeds 0..99. Training draws seeds from
# 900,000 up and planner tuning used 500,000.., so none of these was ever seen.
suite: {first_seed: 0, episodes: 100}
timing:
  duration: 15.0
communication:
  radio_range: 60.0
  n_com: [1, 2, 4, 8]
map:
  extent: {min: [-60, -60], max: [60, 60]}
  junction: {center: [0, 0], road_half_width: 7.0, sidewalk: 3.0, block: 50.0}
groups:
  - name: ego
    kind: car
    comm_priority: 0
    speed: [7.0, 11.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -40], size: [0.4, 10]}}
    goal: {box: {center: [1.75, 50], size: [0.4, 6]}}
  - name: lead_truck
    kind: truck
    static: true
    heading_deg: 90
    comm_priority: 1
    start: {box: {center: [5.25, -12.5], size: [0.3, 1.0]}}
  - name: queued_trucks
    kind: truck
    count: 2
    static: true
    heading_deg: 90
    comm_priority: 5
    start: {row: {origin: [5.25, -23], step: [0, -10], jitter: 0.4}}
  - name: runner
    kind: car
    comm_priority: 3
    speed: [8.0, 12.0]
    speed_change_every: 1.5
    start: {box: {center: [45, 1.75], size: [10, 0.4]}}
    goal: {box: {center: [-50, 1.75], size: [6, 0.4]}}
    pace: {with: ego, at: [1.75, 1.75], offset: [-0.8, 0.8]}
  - name: waiting_car
    kind: car
    static: true
    heading_deg: 180
    comm_priority: 2
    start: {box: {center: [10.0, 5.25], size: [1.0, 0.3]}}
  - name: trailing
    kind: car
    comm_priority: 4
    speed: [7.0, 11.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -58], size: [0.4, 10]}}
    goal: {box: {center: [1.75, 40], size: [0.4, 6]}}
  - name: oncoming
    kind: car
    comm_priority: 6
    speed: [7.0, 11.0]
    speed_change_every: 1.5
    start: {box: {center: [-1.75, 45], size: [0.4, 10]}}
    goal: {box: {center: [-1.75, -50], size: [0.4, 6]}}
