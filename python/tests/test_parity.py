"""Driving an episode through the environment gives `coordinator eval --closed-loop`'s
outcomes for the same seed, planner by planner; its figures, summarised or run as a suite
from Python, are that run's result.json."""

import json
import subprocess

import pytest
from repo import MODEL, ROOT, release_binary, scenario

import mate

# A tuning seed: the suite seeds are held out.
SEED = 500_001
N_COM = 8


@pytest.fixture(scope="module")
def coordinator_dir(tmp_path_factory):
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
    return out / "closed-loop-reactive" / "blind_corner"


@pytest.fixture(scope="module")
def coordinator_runs(coordinator_dir):
    lines = (coordinator_dir / "episodes.jsonl").read_text().splitlines()
    episode = json.loads(lines[1])
    assert episode["seed"] == SEED
    return {run["driver"]: run["outcomes"] for run in episode["runs"] if run["n_com"] == N_COM}


@pytest.fixture(scope="module")
def coordinator_result(coordinator_dir):
    return json.loads((coordinator_dir / "result.json").read_text())


def driven(actions_of, forecast=True, keep_score=False):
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
    return [{k: v for k, v in infos[a]["outcome"].items() if keep_score or k != "score"} for a in infos]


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


def test_the_summary_of_a_policys_outcomes_is_the_drive_tables_row(coordinator_result):
    # Mate's choices made through the environment, summarised as a Python policy's would be.
    figures = mate.summarize([driven(lambda env: env.mate_actions("mate"), keep_score=True)])
    (row,) = [r for r in coordinator_result["rows"] if r["driver"] == "mate" and r["n_com"] == N_COM]
    assert figures["summary"]["drivers"] > 0
    for key in ("summary", "score_interval", "kinds"):
        assert figures[key] == row[key]


def test_the_closed_loop_suite_run_from_python_is_coordinator_evals(coordinator_result):
    sc = mate.Scenario.load(scenario("blind_corner"), [f"communication.n_com=[{N_COM}]"])
    done = []
    suite = mate.drive_suite(mate.Engine(sc, MODEL), [SEED], progress=lambda *d: done.append(d))
    assert done == [(1, 1)]
    for key in ("family", "others", "route", "seeds", "episodes", "rows", "paired", "sharing"):
        assert suite.result[key] == coordinator_result[key], key
    assert "at fault %" in suite.tables["drive"] and "mate vs" in suite.tables["paired"]
