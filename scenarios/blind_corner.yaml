# BlindCorner (docs/design.md, "Scenarios": a junction whose corners are buildings, crossers hidden
# until late). Right-hand traffic; two 7 m roads (one lane each way) cross between buildings
# set back only 2 m (the sidewalk), so the ego, driving north at x = 1.75, cannot see along
# the cross street until its nose is almost in the junction. Crossers from the left
# (eastbound, y = -1.75) and the right (westbound, y = 1.75) are paced to reach the ego's
# path within about a second of it; a pedestrian walking west on the south crosswalk
# (y = -4.5) is paced the same way and hidden by the south-east building. A roadside unit on
# the north-east corner (static infrastructure, communicates second) sees all four arms.
# A trailing car follows the ego, a second car follows the right crosser, one car oncoming.
# Calibration (RESULTS.md "Calibration"): every mobile car changes speed every 1.5 s and the
# crossing cars are paced within ±0.8 s of the ego, so keeping speed no longer replays the
# collision-free ground truth (on the first calibration, with 3 s knots and ±1.2 s, keeping
# speed collided on 0.8 % of the ego's instances, against MATE's 6 %).
name: blind_corner
description: Junction between buildings; crossers and a pedestrian hidden until late.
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
  extent: {min: [-50, -50], max: [50, 50]}
  junction: {center: [0, 0], road_half_width: 3.5, sidewalk: 2.0, block: 50.0}
groups:
  - name: ego
    kind: car
    comm_priority: 0
    speed: [6.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -35], size: [0.4, 10]}}
    goal: {box: {center: [1.75, 44], size: [0.4, 6]}}
  - name: roadside_unit
    kind: infrastructure
    comm_priority: 1
    start: {point: [4.5, 4.5]}
  - name: from_left
    kind: car
    comm_priority: 2
    speed: [7.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [-40, -1.75], size: [10, 0.4]}}
    goal: {box: {center: [44, -1.75], size: [6, 0.4]}}
    pace: {with: ego, at: [1.75, -1.75], offset: [-0.8, 0.8]}
  - name: from_right
    kind: car
    comm_priority: 3
    speed: [7.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [40, 1.75], size: [10, 0.4]}}
    goal: {box: {center: [-44, 1.75], size: [6, 0.4]}}
    pace: {with: ego, at: [1.75, 1.75], offset: [-0.8, 0.8]}
  - name: trailing
    kind: car
    comm_priority: 4
    speed: [6.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [1.75, -52], size: [0.4, 8]}}
    goal: {box: {center: [1.75, 33], size: [0.4, 6]}}
  - name: oncoming
    kind: car
    comm_priority: 5
    speed: [6.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [-1.75, 40], size: [0.4, 10]}}
    goal: {box: {center: [-1.75, -44], size: [0.4, 6]}}
  - name: follower
    kind: car
    comm_priority: 6
    speed: [7.0, 10.0]
    speed_change_every: 1.5
    start: {box: {center: [56, 1.75], size: [8, 0.4]}}
    goal: {box: {center: [-33, 1.75], size: [6, 0.4]}}
  - name: pedestrian
    kind: pedestrian
    comm_priority: 7
    speed: [1.2, 1.8]
    start: {box: {center: [10, -4.5], size: [4, 0.2]}}
    goal: {box: {center: [-10, -4.5], size: [4, 0.2]}}
    pace: {with: ego, at: [1.75, -4.5], offset: [-1.5, 1.5]}
