"""Driving an episode through the environment gives `coordinator eval --closed-loop`'s
outcomes for the same seed, planner by planner."""

import json
import subprocess

import pytest
from repo import MODEL, ROOT, release_binary, scenario

import mate

# A tuning seed: the suite seeds are held out.
SEED = 500_001
N_COM = 8


@pytest.fixture(scope="module")
def coordinator_runs(tmp_path_factory):
    coordinator = release_binary("coordinator")
    out = tmp_path_factory.mktemp("closed-loop")
    subprocess.run(
        [
            str(coordinator), "eval", scenario("blind_corner"),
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


def driven(actions_of, forecast=True):
    env = mate.DrivingEnv(
        scenario("blind_corner"),
        model=MODEL,
        n_com=N_COM,
        others="reactive",
        forecast=forecast,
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


def test_an_episode_without_forecasts_drives_keep_speed_and_refuses_mate(coordinator_runs):
    assert driven(lambda env: dict.fromkeys(env.agents, 0), forecast=False) == coordinator_runs["keep-speed"]
    with pytest.raises(ValueError, match="forecasts nothing"):
        driven(lambda env: env.mate_actions("mate"), forecast=False)
