# CrissCross (paper, "Communication-Critical Simulator"): 30 vehicles whose straight routes
# cross chaotically in open space. Starts are uniform on a circle of radius 50 m, goals
# across it (opposite bearing ± 45°), so routes pass within ~19 m of the centre and meet
# there at closing speeds up to 28 m/s: within the 2.5 s horizon a vehicle arrives from
# well outside the 20 m lidar range, and only a peer nearer to it can see it coming.
# A random subset of n_com vehicles communicates; the rest are silent.
# Calibration (RESULTS.md "Calibration"): 30 vehicles whose speeds change every 1.5 s. The
# first calibration (20 vehicles, 3 s knots) let keeping speed collide on only 3.4 % of the
# instances with random candidates at 17 %; 40 vehicles did not generate in 400 s.
name: crisscross
description: 30 vehicles crossing an open square on straight lines; n_com of them communicate.
seed: 0
# The held-out evaluation suite of `coordinator eval`: seeds 0..99. Training draws seeds from
# 900,000 up and planner tuning used 500,000.., so none of these was ever seen.
suite: {first_seed: 0, episodes: 100}
timing:
  duration: 24.0
communication:
  radio_range: 60.0
  n_com: [1, 5, 10, 15]
map:
  extent: {min: [-60, -60], max: [60, 60]}
groups:
  - name: traffic
    kind: car
    count: 30
    speed: [6.0, 14.0]
    speed_change_every: 1.5
    delay: [0.0, 5.0]
    start: {circle: {center: [0, 0], radius: 50}}
    goal: {across: {center: [0, 0], radius: 50, spread_deg: 90}}
# At 30 vehicles about one seed in 150 exhausts the default 5 fresh routes for one vehicle
# (seed 1,003,002 did); 20 generate every seed tried (1,003,000..1,003,150 and the suite).
generation: {max_replacements: 20}
