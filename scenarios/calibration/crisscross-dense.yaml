# A recalibration candidate for CrissCross (RESULTS.md "Next"): 30 vehicles instead of 20 and
# speed knots every 1.5 s instead of 3 s, so that keeping speed no longer replays a
# collision-free future and random candidates collide more often. Not in the default suite
# (`coordinator eval scenarios/` does not read this folder) and not trained on yet.

# CrissCross (paper, "Communication-Critical Simulator"): vehicles whose straight routes
# cross chaotically in open space. Starts are uniform on a circle of radius 50 m, goals
# across it (opposite bearing ± 45°), so routes pass within ~19 m of the centre and meet
# there at closing speeds up to 28 m/s: within the 2.5 s horizon a vehicle arrives from
# well outside the 20 m lidar range, and only a peer nearer to it can see it coming.
# A random subset of n_com vehicles communicates; the rest are silent.
name: crisscross-dense
description: CrissCross recalibration candidate, 30 vehicles whose speeds change every 1.5 s (not yet trained on).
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
