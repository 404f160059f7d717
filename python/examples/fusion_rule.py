"""A fusion rule written in Python, scored on one suite episode beside mate's own.

Every planning instance of BlindCorner's first suite episode at its largest n_com, with the
replies the ego received; the rule below ranks the candidates, and the truth says whether its
top-1 collides. Run from the repository root: python python/examples/fusion_rule.py
"""

import numpy as np

import mate

engine = mate.Engine(mate.Scenario.load("scenarios/blind_corner.yaml"))
instances = mate.plan_episode(engine, seed=0)


def most_cautious(costs, entropies):
    """Per waypoint the highest cost any contributor is confident of, summed over waypoints:
    costs and entropies are [contributors, candidates, waypoints], the ego's own first."""
    confidence = 1.0 - entropies / np.log(3.0)
    return (costs * confidence).max(axis=0).sum(axis=1)


ours = sum(i["collides"][int(np.argmin(most_cautious(i["costs"], i["entropies"])))] for i in instances)
mates = sum(i["collides"][i["top1"]["mate"]] for i in instances)
spec = engine.fusion("mate")
_, ranking = mate.fuse(instances[0]["costs"], instances[0]["entropies"], **spec)
assert ranking[0] == instances[0]["top1"]["mate"]  # mate.fuse is mate's own fusion
n = len(instances)
print(f"{n} instances; top-1 collides: {ours / n:.1%} with this rule, {mates / n:.1%} with mate's ({spec['rule']})")
