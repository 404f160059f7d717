"""Driving an episode through the environment gives `coordinator eval --closed-loop`'s
outcomes for the same seed, planner by planner."""

import json
import os
import subprocess
from pathlib import Path

import pytest

import mate

ROOT = Path(__file__).resolve().parents[2]
MODEL = str(ROOT / "models" / "forecaster.onnx")
COORDINATOR = Path(os.environ.get("MATE_COORDINATOR", ROOT / "target" / "release" / "coordinator"))
# A tuning seed: the suite seeds are held out.
SEED = 500_001
N_COM = 8


@pytest.fixture(scope="module")
def coordinator_runs(tmp_path_factory):
    if not COORDINATOR.exists():
        if os.environ.get("MATE_REQUIRE_PARITY"):
            pytest.fail(f"{COORDINATOR}: no such binary (cargo build --release)")
        pytest.skip(f"{COORDINATOR} is not built (cargo build --release)")
    out = tmp_path_factory.mktemp("closed-loop")
    subprocess.run(
        [
            str(COORDINATOR), "eval", str(ROOT / "scenarios" / "blind_corner.yaml"),
            "--closed-loop", "reactive", "--episodes", "1", "--seed", str(SEED),
            "--set", f"communication.n_com=[{N_COM}]", "--model", MODEL,
            "--out", str(out), "--no-cache",
        ],
        check=True,
        capture_output=True,
        cwd=ROOT,
    )
    lines = (out / "closed-loop-reactive" / "blind_corner" / "episodes.jsonl").read_text().splitlines()
    episode = json.loads(lines[1])
    assert episode["seed"] == SEED
    return {run["driver"]: run["outcomes"] for run in episode["runs"] if run["n_com"] == N_COM}


def driven(actions_of):
    env = mate.DrivingEnv(
        str(ROOT / "scenarios" / "blind_corner.yaml"),
        model=MODEL,
        n_com=N_COM,
        others="reactive",
    )
    env.reset(seed=SEED)
    while env.agents:
        *_, infos = env.step(actions_of(env))
    return [{k: v for k, v in infos[a]["outcome"].items() if k != "score"} for a in infos]


@pytest.mark.parametrize("planner", mate.Engine.drivers())
def test_each_planners_choices_drive_its_closed_loop_episode(coordinator_runs, planner):
    assert driven(lambda env: env.mate_actions(planner)) == coordinator_runs[planner]


def test_picks_made_in_python_drive_as_the_planner_they_copy(coordinator_runs):
    # Keep speed: the first candidate of the dictionary of the driver's speed.
    assert driven(lambda env: dict.fromkeys(env.agents, 0)) == coordinator_runs["keep-speed"]
