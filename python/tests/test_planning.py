"""Open-loop planning through Python: fusing an instance's replies with `mate.fuse` gives
every planner's top-1, and its collision outcome is `coordinator eval`'s, on a suite episode."""

import json
import subprocess

import numpy as np
import pytest
from repo import MODEL, ROOT, release_binary, scenario

import mate

SEED = 0  # the first suite episode
N_COM = 8
FUSING = [p for p in mate.Engine.planners() if p != "keep-speed"]


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    coordinator = release_binary("coordinator")
    out = tmp_path_factory.mktemp("open-loop")
    subprocess.run(
        [str(coordinator), "eval", scenario("blind_corner"), "--episodes", "1", "--seed", str(SEED),
         "--set", f"communication.n_com=[{N_COM}]", "--model", MODEL, "--out", str(out), "--no-cache"],
        check=True, capture_output=True, cwd=ROOT,
    )
    lines = (out / "blind_corner" / "episodes.jsonl").read_text().splitlines()
    header, episode = json.loads(lines[0]), json.loads(lines[1])
    assert episode["seed"] == SEED
    planners = header["planners"]
    return {
        (row["frame"], row["vehicle"]): {p: o["top1"] for p, o in zip(planners, row["per_n_com"][0]["outcomes"])}
        for row in episode["instances"]
        if row["per_n_com"][0] is not None
    }


@pytest.fixture(scope="module")
def engine():
    return mate.Engine(mate.Scenario.load(scenario("blind_corner"), [f"communication.n_com=[{N_COM}]"]), MODEL)


@pytest.mark.parametrize("planner", FUSING)
def test_fusing_in_python_gives_the_planners_top1_and_its_collisions(evaluated, engine, planner):
    instances = mate.plan_episode(engine, SEED, planner=planner)
    assert len(instances) == len(evaluated) > 0
    spec = engine.fusion(planner)
    for inst in instances:
        _, ranking = mate.fuse(inst["costs"], inst["entropies"], **spec)
        assert ranking[0] == inst["top1"][planner]
        collides = inst["collides"][ranking[0]]
        assert collides == evaluated[(inst["frame"], inst["vehicle"])][planner]


def test_fuse_checks_its_input():
    c = np.zeros((2, 80, 5), np.float32)
    with pytest.raises(ValueError, match="shape"):
        mate.fuse(c, np.zeros((1, 80, 5), np.float32))
    with pytest.raises(ValueError, match="rule"):
        mate.fuse(c, c, rule="vote")
    with pytest.raises(ValueError, match="unknown planner"):
        mate.Engine(mate.Scenario.load(scenario("blind_corner")), MODEL).fusion("nobody")
