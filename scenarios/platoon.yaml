# Platoon: a held-out family. No forecaster was trained on it and no planner parameter was
# tuned on it (models/forecaster.json lists the training families); it exists to show whether
# what was learnt on CrissCross, BlindCorner and RedLight carries over.
# Right-hand traffic; an avenue (7 m, one lane each way) crosses a street between buildings set
# back 3 m (BlindCorner: 2 m). Four cars drive north in a platoon at x = 1.75, 10-20 m apart,
# each changing speed every 1.5 s, so a follower must read the speed changes of the car ahead.
# A car is parked on the south kerb of the street to the west, its front 6-8 m from the
# junction (static, communicates second): it sees that street, which the buildings hide from
# the platoon, and into the junction.
# A crosser from the left (eastbound, y = -1.75) is paced to reach the ego's path within
# ±0.8 s of the ego, a crosser from the right (westbound, y = 1.75) to reach the first
# follower's path within ±0.8 s of it; one car comes the other way.
# Communicating order: ego, parked car, first follower, left crosser, second follower, right
# crosser, third follower, oncoming.
# Calibration (tuning seeds 500,000-500,015, the forecaster of commit eaea168; top-1 %):
#   coordinator eval scenarios/platoon.yaml --seed 500000 --episodes 16 --out DIR
#   n_com | random | keep speed | visible-only oracle | oracle
#     1   |  28.6  |    1.7     |         4.3         |  0.9
#     8   |  23.3  |   11.7     |         4.2         |  1.7
name: platoon
description: A platoon of four through a blind junction past a parked car; crossers paced with the first two.
seed: 0
# The held-out evaluation suite of `coordinator eval`: seeds 0..99. Nothing was trained or
# tuned on any seed of this family.
suite: {first_seed: 0, episodes: 100}
timing:
  duration: 15.0
communication:
  radio_range: 60.0
  n_com: [1, 2, 4, 8]
map:
  extent: {min: [-60, -100], max: [60, 60]}
  junction: {center: [0, 0], road_half_width: 3.5, sidewalk: 3.0, block: 50.0}
groups:
  - name: ego
    kind: car
    comm_priority: 0
    speed: [8.0, 12.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -40], size: [0.4, 6]}}
    goal: {box: {center: [1.75, 52], size: [0.4, 4]}}
  - name: parked
    kind: car
    static: true
    heading_deg: 0
    comm_priority: 1
    start: {box: {center: [-12, -4.9], size: [2.0, 0.1]}}
  - name: first_follower
    kind: car
    comm_priority: 2
    speed: [8.0, 12.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -55], size: [0.4, 4]}}
    goal: {box: {center: [1.75, 40], size: [0.4, 4]}}
  - name: from_left
    kind: car
    comm_priority: 3
    speed: [7.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [-40, -1.75], size: [10, 0.4]}}
    goal: {box: {center: [44, -1.75], size: [6, 0.4]}}
    pace: {with: ego, at: [1.75, -1.75], offset: [-0.8, 0.8]}
  - name: second_follower
    kind: car
    comm_priority: 4
    speed: [8.0, 12.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -70], size: [0.4, 4]}}
    goal: {box: {center: [1.75, 28], size: [0.4, 4]}}
  - name: from_right
    kind: car
    comm_priority: 5
    speed: [7.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [40, 1.75], size: [10, 0.4]}}
    goal: {box: {center: [-44, 1.75], size: [6, 0.4]}}
    pace: {with: first_follower, at: [1.75, 1.75], offset: [-0.8, 0.8]}
  - name: third_follower
    kind: car
    comm_priority: 6
    speed: [8.0, 12.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -85], size: [0.4, 4]}}
    goal: {box: {center: [1.75, 16], size: [0.4, 4]}}
  - name: oncoming
    kind: car
    comm_priority: 7
    speed: [6.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [-1.75, 40], size: [0.4, 10]}}
    goal: {box: {center: [-1.75, -50], size: [0.4, 6]}}
