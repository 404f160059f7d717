# City (a scale family beyond the paper; docs/design.md, "Scenarios"): a grid of 5 x 4
# junctions (north-south streets at x = -80, -40, 0, 40, 80; east-west streets at
# y = -60, -20, 20, 60), 7 m roads with one lane each way (right-hand traffic: northbound at
# x + 1.75, southbound x - 1.75, eastbound y - 1.75, westbound y + 1.75) between 29 m building
# blocks set back only 2 m (the sidewalk), as in BlindCorner. Every junction has five cars of
# its own: one approaching on each arm, 18-21 m before it, and a second 28-34 m behind the
# northbound one; each crosses that junction only and parks 24-34 m past it, just before the
# next junction (cars stay parked at their goals, so no car's route may pass another's goal).
# 100 cars, every one in the communicating order (ties shuffled per seed), so n_com goes to
# 100 and the first n_com are a random subset, as in CrissCross.
# Communication-critical: the blocks hide the cross street until a car's nose is almost in
# the junction, and every car departs 2-4 s in, at 8-13 m/s changing every 1.5 s, so the
# four arms of a junction reach it within the same three seconds or so: a crosser is
# hidden until the last second, while the crosser itself, and the cars at the neighbouring
# junctions (40 m away, inside the 60 m radio range), see it.
# Smaller cities at the same density: car i of every group belongs to junction i (row by
# row, `grid` regions), so `--set groups.K.count=J` for K = 0..4 is the first J junctions:
# N = 10, 25, 50 with J = 2, 5, 10 (give a sweep that fits, e.g.
# `--set communication.n_com=[1,5,10]` for N = 10).
# Calibration (tuning seeds 500,000-500,015, every car an ego at n_com = 100; top-1 %):
#   coordinator eval scenarios/city.yaml --seed 500000 --episodes 16 --out DIR
#   n_com | random | keep speed | visible-only oracle | oracle | floor
#     1   |  34.2  |    17.6    |        10.8         |   3.9  |  2.9
#    10   |  33.7  |    18.9    |        11.4         |   5.2  |  3.5
#   100   |  32.0  |    18.1    |        11.2         |   5.2  |  3.7
# With 50 m blocks and 7-12 m/s random was 24 %, keep speed 10 %, the oracles 4.9 / 2.1 %.
# Generation: 0.1-0.7 s a seed; one episode of the whole sweep (100 cars forecasting every
# frame) takes about 30 s of `coordinator eval` on one core.
name: city
description: A 5 x 4 grid of junctions between building blocks; 100 cars, all may communicate.
seed: 0
# The held-out evaluation suite of `coordinator eval`: seeds 0..99. Training draws seeds from
# 900,000 up and planner tuning used 500,000.., so none of these was ever seen.
suite: {first_seed: 0, episodes: 100}
timing:
  duration: 15.0
communication:
  radio_range: 60.0
  n_com: [1, 10, 25, 50, 100]
map:
  extent: {min: [-120, -100], max: [120, 100]}
  buildings:
    - {center: [-100, -80], size: [29, 29]}
    - {center: [-60, -80], size: [29, 29]}
    - {center: [-20, -80], size: [29, 29]}
    - {center: [20, -80], size: [29, 29]}
    - {center: [60, -80], size: [29, 29]}
    - {center: [100, -80], size: [29, 29]}
    - {center: [-100, -40], size: [29, 29]}
    - {center: [-60, -40], size: [29, 29]}
    - {center: [-20, -40], size: [29, 29]}
    - {center: [20, -40], size: [29, 29]}
    - {center: [60, -40], size: [29, 29]}
    - {center: [100, -40], size: [29, 29]}
    - {center: [-100, 0], size: [29, 29]}
    - {center: [-60, 0], size: [29, 29]}
    - {center: [-20, 0], size: [29, 29]}
    - {center: [20, 0], size: [29, 29]}
    - {center: [60, 0], size: [29, 29]}
    - {center: [100, 0], size: [29, 29]}
    - {center: [-100, 40], size: [29, 29]}
    - {center: [-60, 40], size: [29, 29]}
    - {center: [-20, 40], size: [29, 29]}
    - {center: [20, 40], size: [29, 29]}
    - {center: [60, 40], size: [29, 29]}
    - {center: [100, 40], size: [29, 29]}
    - {center: [-100, 80], size: [29, 29]}
    - {center: [-60, 80], size: [29, 29]}
    - {center: [-20, 80], size: [29, 29]}
    - {center: [20, 80], size: [29, 29]}
    - {center: [60, 80], size: [29, 29]}
    - {center: [100, 80], size: [29, 29]}
groups:
  - name: northbound
    kind: car
    count: 20
    speed: [8.0, 13.0]
    speed_change_every: 1.5
    delay: [2.0, 4.0]
    start: {grid: {origin: [-78.25, -79.5], step: [40, 0], columns: 5, row_step: [0, 40], size: [0.4, 3]}}
    goal: {grid: {origin: [-78.25, -27.5], step: [40, 0], columns: 5, row_step: [0, 40], size: [0.4, 3]}}
  - name: northbound_trailing
    kind: car
    count: 20
    speed: [8.0, 13.0]
    speed_change_every: 1.5
    delay: [2.0, 4.0]
    start: {grid: {origin: [-78.25, -90.75], step: [40, 0], columns: 5, row_step: [0, 40], size: [0.4, 5.5]}}
    goal: {grid: {origin: [-78.25, -34.5], step: [40, 0], columns: 5, row_step: [0, 40], size: [0.4, 3]}}
  - name: southbound
    kind: car
    count: 20
    speed: [8.0, 13.0]
    speed_change_every: 1.5
    delay: [2.0, 4.0]
    start: {grid: {origin: [-81.75, -40.5], step: [40, 0], columns: 5, row_step: [0, 40], size: [0.4, 3]}}
    goal: {grid: {origin: [-81.75, -92.5], step: [40, 0], columns: 5, row_step: [0, 40], size: [0.4, 3]}}
  - name: eastbound
    kind: car
    count: 20
    speed: [8.0, 13.0]
    speed_change_every: 1.5
    delay: [2.0, 4.0]
    start: {grid: {origin: [-99.5, -61.75], step: [40, 0], columns: 5, row_step: [0, 40], size: [3, 0.4]}}
    goal: {grid: {origin: [-47.5, -61.75], step: [40, 0], columns: 5, row_step: [0, 40], size: [3, 0.4]}}
  - name: westbound
    kind: car
    count: 20
    speed: [8.0, 13.0]
    speed_change_every: 1.5
    delay: [2.0, 4.0]
    start: {grid: {origin: [-60.5, -58.25], step: [40, 0], columns: 5, row_step: [0, 40], size: [3, 0.4]}}
    goal: {grid: {origin: [-112.5, -58.25], step: [40, 0], columns: 5, row_step: [0, 40], size: [3, 0.4]}}
