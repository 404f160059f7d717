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
def evaluated_dir(tmp_path_factory):
    coordinator = release_binary("coordinator")
    out = tmp_path_factory.mktemp("open-loop")
    subprocess.run(
        [str(coordinator), "eval", scenario("blind_corner"), "--episodes", "1", "--seed", str(SEED),
         "--set", f"communication.n_com=[{N_COM}]", "--model", MODEL, "--out", str(out), "--no-cache"],
        check=True, capture_output=True, cwd=ROOT,
    )
    return out / "blind_corner"


@pytest.fixture(scope="module")
def evaluated(evaluated_dir):
    lines = (evaluated_dir / "episodes.jsonl").read_text().splitlines()
    header, episode = json.loads(lines[0]), json.loads(lines[1])
    assert episode["seed"] == SEED
    planners = header["planners"]
    return {
        (row["frame"], row["vehicle"]): {
            **{p: o["top1"] for p, o in zip(planners, row["per_n_com"][0]["outcomes"])},
            "oracle": row["oracle"],
        }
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


def test_the_oracle_ranks_against_the_instances_labels_as_the_tables_oracle(evaluated, engine):
    instances = mate.plan_episode(engine, SEED)
    assert instances
    for inst in instances:
        ranking = engine.oracle(inst["dictionary"], inst["labels"])
        assert sorted(ranking) == list(range(inst["dictionary"].candidates))
        assert inst["collides"][ranking[0]] == inst["oracle_collides"]
        assert inst["oracle_collides"] == evaluated[(inst["frame"], inst["vehicle"])]["oracle"]
    with pytest.raises(ValueError, match="shape"):
        engine.oracle(instances[0]["dictionary"], instances[0]["labels"][:2])


def test_the_suite_run_from_python_has_coordinator_evals_figures(evaluated_dir, engine):
    expected = json.loads((evaluated_dir / "result.json").read_text())
    suite = mate.evaluate(engine, [SEED], threads=1)
    # All but the run's own seconds.
    for key in ("family", "seeds", "episodes", "planners", "rows", "egos", "forecast", "rank_curve", "payload"):
        assert suite.result[key] == expected[key], key
    assert suite.tables["collisions"] == (evaluated_dir / "collisions.md").read_text()


def test_fuse_checks_its_input():
    c = np.zeros((2, 80, 5), np.float32)
    with pytest.raises(ValueError, match="shape"):
        mate.fuse(c, np.zeros((1, 80, 5), np.float32))
    with pytest.raises(ValueError, match="rule"):
        mate.fuse(c, c, rule="vote")
    with pytest.raises(ValueError, match="unknown planner"):
        mate.Engine(mate.Scenario.load(scenario("blind_corner")), MODEL).fusion("nobody")
