"""Environment steps per second against the Rust loop under it, in one run.

For each fleet size and with the forecaster on and off, drives the same episodes twice,
interleaved: once in Rust alone (`Drive.drive_to_end`, no return to Python between frames)
and once through `DrivingEnv` (a Python loop: `mate_actions`, `step`, the observation dicts).
Both make the same choices (mate's with the forecaster, keep speed's without), so the
difference is what the binding and the environment cost. Each episode is driven `--repeats`
times on each side, the two sides alternating, and each side keeps its fastest run (the
machine's noise only adds time). Prints the medians over the episodes of each side's frames per
second and of the paired cost: the environment's time over the Rust loop's on the same
episode, less one (episodes differ in length and traffic far more than the two sides do).

  python python/benches/env_rate.py [--episodes 6] [--repeats 3] [--fleets 8 30]   (from the repository root)
"""

import argparse
import statistics
import time

import mate

SEEDS_FROM = 900_000  # training seeds: the suites are held out


# Each side makes, drives and drops one episode (dropping 30 vehicles' state takes a few ms).
def rust_seconds(engine, seed, n_com, forecast, planner):
    started = time.perf_counter()
    drive = mate.Drive(engine, seed, n_com, "reactive", True, forecast)
    frames = drive.drive_to_end(planner)
    del drive
    return time.perf_counter() - started, frames


def env_seconds(env, seed, planner):
    started = time.perf_counter()
    env.reset(seed=seed)
    frames = 0
    while env.agents:
        env.step(env.mate_actions(planner))
        frames += 1
    env.close()
    return time.perf_counter() - started, frames


def main():
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="scenarios/crisscross.yaml")
    p.add_argument("--model", default="models/forecaster.onnx")
    p.add_argument("--episodes", type=int, default=6)
    p.add_argument("--repeats", type=int, default=3, help="runs of each episode on each side")
    p.add_argument("--fleets", type=int, nargs="+", default=[8, 30], help="communicating vehicles (n_com)")
    args = p.parse_args()
    print("| vehicles | forecaster | Rust loop, frames/s | environment, frames/s | environment's cost over Rust, paired |")
    print("|---|---|---|---|---|")
    for n_com in args.fleets:
        sc = mate.Scenario.load(args.scenario, [f"communication.n_com=[{n_com}]"])
        engine = mate.Engine(sc, args.model)
        for forecast in (True, False):
            planner = "mate" if forecast else "keep-speed"
            env = mate.DrivingEnv(sc, engine=engine, n_com=n_com, forecast=forecast, first_seed=SEEDS_FROM)
            rust, ours, cost = [], [], []
            for e in range(args.episodes):
                seed = SEEDS_FROM + e
                # Alternate which runs first, so that neither always meets a cold cache.
                runs = [("rust", lambda: rust_seconds(engine, seed, n_com, forecast, planner)),
                        ("env", lambda: env_seconds(env, seed, planner))]
                took = {}
                for r in range(args.repeats):
                    for name, run in runs if (e + r) % 2 == 0 else runs[::-1]:
                        took[name] = min(took.get(name, (float("inf"), 0)), run())
                (tr, fr), (te, fe) = took["rust"], took["env"]
                assert fr == fe, f"seed {seed}: {fr} frames in Rust, {fe} through the environment"
                rust.append(fr / tr)
                ours.append(fe / te)
                cost.append(te / tr - 1)
            r, o, c = statistics.median(rust), statistics.median(ours), statistics.median(cost)
            name = "network (mate's choices)" if forecast else "none (keep speed)"
            print(f"| {n_com} | {name} | {r:.1f} | {o:.1f} | {100 * c:+.1f} % |", flush=True)


if __name__ == "__main__":
    main()
