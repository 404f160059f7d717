"""A driving policy written in Python, measured as the closed-loop tables measure every planner.

The policy keeps its speed unless its lidar returns from the lane ahead, within 12 m: then it
takes the candidate that goes least far. It drives BlindCorner's reactive episodes through
`mate.DrivingEnv` without forecasts, beside keep speed, and `mate.summarize` gives each the
figures of a row of `coordinator eval --closed-loop`'s drive table. Tuning seeds: the suite
is held out. Run from the repository root: python python/examples/policy_figures.py
"""

import numpy as np

import mate

SEEDS = range(500_000, 500_005)
env = mate.DrivingEnv("scenarios/blind_corner.yaml", others="reactive", forecast=False)
sc = env.scenario
centre, cells = sc.grid_size // 2, lambda metres: int(metres / sc.cell_size)
# Row 0 is the far front, column 0 the far left (mate_wire::bev).
ahead = np.s_[centre - cells(12.0) : centre - cells(2.5), centre - cells(1.5) : centre + cells(1.5)]


def cautious(env):
    actions = {}
    for agent in env.agents:
        view = env.drive.observe(env.agent_id(agent))
        if view["hits"][ahead].any():
            reach = np.linalg.norm(mate.Dictionary(view["speed"]).poses()[:, -1, :2], axis=1)
            actions[agent] = int(np.argmin(reach))
        else:
            actions[agent] = 0  # keep speed: the dictionary's first candidate
    return actions


def episodes(policy):
    for seed in SEEDS:
        env.reset(seed=seed)
        while env.agents:
            *_, infos = env.step(policy(env))
        yield [info["outcome"] for info in infos.values()]


for name, policy in [("keep speed", lambda env: dict.fromkeys(env.agents, 0)), ("cautious", cautious)]:
    figures = mate.summarize(episodes(policy))
    s, (low, high) = figures["summary"], figures["score_interval"]
    print(
        f"{name}: {s['drivers']} drivers, at fault {s['at_fault_collisions'] / s['drivers']:.1%}, "
        f"success {s['successes'] / s['drivers']:.1%}, score {s['mean_score']:.3f} [{low:.3f}, {high:.3f}]"
    )
