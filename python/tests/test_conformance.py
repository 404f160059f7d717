"""PettingZoo's and Gymnasium's own conformance tests on the driving environment, on every
shipped family."""

import pytest
from gymnasium.utils.env_checker import check_env
from pettingzoo.test import parallel_api_test, parallel_seed_test

from repo import MODEL, scenario

import mate

# The city at its largest n_com (100 drivers) costs minutes per episode: its conformance is
# checked with 10 of them. The API does not depend on the forecaster: these run the kinematic
# one, a fraction of the network's time (the parity tests drive the network).
FAMILIES = {
    "crisscross": None,
    "blind_corner": None,
    "red_light": None,
    "platoon": None,
    "city": 10,
}


def make(family, **kwargs):
    return mate.DrivingEnv(
        scenario(family),
        model=MODEL,
        forecaster="kinematic",
        n_com=FAMILIES[family],
        **kwargs,
    )


@pytest.mark.parametrize("family", FAMILIES)
def test_parallel_api(family):
    env = make(family)
    assert env.possible_agents, "every family has drivers"
    parallel_api_test(env, num_cycles=1000)


@pytest.mark.parametrize("family", FAMILIES)
def test_parallel_seed(family):
    parallel_seed_test(lambda: make(family), num_cycles=1000)


@pytest.mark.parametrize("family", ["blind_corner", "platoon"])
def test_single_driver_check_env(family):
    env = mate.SingleDriverEnv(
        scenario(family), model=MODEL, forecaster="kinematic", n_com=FAMILIES[family]
    )
    check_env(env, skip_render_check=True)


def test_observations_are_in_their_spaces_and_episodes_end_with_scores():
    env = make("blind_corner")
    observations, _ = env.reset(seed=3)
    planned = 0
    while env.agents:
        for agent, obs in observations.items():
            assert env.observation_space(agent).contains(obs), agent
        actions = {a: env.action_space(a).sample() for a in env.agents}
        planned += sum(obs["plans"] for obs in observations.values())
        observations, rewards, terminations, truncations, infos = env.step(actions)
    assert planned > 0
    assert all(truncations.values()) and not any(terminations.values())
    for agent, reward in rewards.items():
        assert reward == infos[agent]["outcome"]["score"]
        assert 0.0 <= reward <= 1.0


def test_bad_input_names_the_field():
    with pytest.raises(ValueError, match="timing.t_past"):
        mate.Scenario.load(scenario("crisscross"), ["timing.t_past=abc"])
    with pytest.raises(ValueError, match="no-such.yaml"):
        mate.Scenario.load(scenario("no-such"))
    sc = mate.Scenario.load(scenario("crisscross"))
    with pytest.raises(ValueError, match="forecaster"):
        mate.Engine(sc, MODEL, "psychic")
    with pytest.raises(ValueError, match="unknown driver"):
        mate.Drive(mate.Engine(sc, MODEL), 0, 2).choices("nobody")


def test_parallel_api_with_replies_and_each_planning_driver_holds_its_own():
    env = make("blind_corner", replies=True)
    parallel_api_test(env, num_cycles=1000)
    observations, _ = env.reset(seed=3)
    held = 0
    while env.agents:
        for agent, obs in observations.items():
            assert env.observation_space(agent).contains(obs), agent
            if obs["plans"]:
                own = env.drive.communicating.index(env.agent_id(agent))
                assert obs["replies"]["received"][own] == 1
                held += int(obs["replies"]["received"].sum())
        observations, *_ = env.step(env.mate_actions())
    assert held > 0
