"""Closed-loop driving as a PettingZoo ParallelEnv (one agent per driver: a communicating
mobile vehicle) and a Gymnasium wrapper for one driver among planners.

An episode is `coordinator eval --closed-loop`'s: the same seed gives the same world, and
stepping it with a planner's own choices gives that planner's episode
(`tests/test_parity.py`). At each frame a driver that plans picks a candidate of the
dictionary of its odometry speed; a driver that does not plan this frame (before its
mission starts, or once it has parked or collided) replays its ground truth, and its action
is ignored.

Reward: 0 at every frame but the last, where each driver gets its driving score
(`mate_sim::drive::Outcome::score`: 0 after an at-fault collision or with less than 20 % of
its route, else the weighted mean of route completion, time-to-collision and comfort, in
[0, 1]). Every driver is truncated at the episode's last frame; none terminates earlier,
since a parked driver can still be hit and its outcome change.

Seeds: `reset(seed=s)` drives episode s. Without a seed, episodes count up from
`first_seed`, by default 900000, the first of the training seeds
(`mate_scenario::FIRST_TRAINING_SEED`): the suite seeds 0-99 are held out for evaluation.
"""

from __future__ import annotations

import functools
import json
from typing import Any

import gymnasium
import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from ._mate import Drive, Engine, Scenario

FIRST_TRAINING_SEED = 900_000


def outcomes(drive: Drive) -> list[dict[str, Any]]:
    """Every driver's outcome so far, in driver order (final once the episode ends)."""
    return json.loads(drive.outcomes_json())


def _scenario(scenario: Scenario | str, overrides: list[str]) -> Scenario:
    if isinstance(scenario, Scenario):
        if overrides:
            raise ValueError("overrides apply to a scenario file, not to a loaded Scenario")
        return scenario
    return Scenario.load(str(scenario), overrides)


class DrivingEnv(ParallelEnv):
    """Every driver of a closed-loop episode, one PettingZoo agent each.

    Observation of a driver (a dict):
      input   float32 [2*T_past, S, S]: the forecaster's input tensor (zeros where the driver
              did not forecast this frame);
      speed   float32 [1]: its odometry speed, m/s;
      route   float32 [5]: start x, start y, goal x, goal y (m), cruise speed (m/s);
      plans   0 or 1: whether it picks a candidate this frame.
    Action: a candidate's index in the dictionary of its speed.
    """

    metadata = {"name": "mate_driving_v0", "render_modes": []}

    def __init__(
        self,
        scenario: Scenario | str,
        *,
        model: str = "models/forecaster.onnx",
        forecaster: str = "network",
        n_com: int | None = None,
        others: str = "reactive",
        route: bool = True,
        overrides: list[str] | None = None,
        first_seed: int = FIRST_TRAINING_SEED,
        engine: Engine | None = None,
    ):
        self.scenario = _scenario(scenario, overrides or [])
        self.engine = engine or Engine(self.scenario, model, forecaster)
        self.n_com = n_com if n_com is not None else max(self.scenario.n_com)
        self.others = others
        self.route = route
        self.render_mode = None
        self._next_seed = first_seed
        probe = Drive(self.engine, first_seed, self.n_com, others, route)
        self.possible_agents = [f"driver_{i}" for i in range(len(probe.drivers))]
        self._candidates = self._dictionary_size(probe)
        self._channels = 2 * self.scenario.t_past
        self._size = self.scenario.grid_size
        self.drive: Drive | None = None
        self.agents: list[str] = []

    @staticmethod
    def _dictionary_size(drive: Drive) -> int:
        sizes = {drive.observe(a)["candidates"] for a in drive.drivers}
        if len(sizes) > 1:
            raise ValueError(f"the drivers' dictionaries differ in size: {sorted(sizes)}")
        return sizes.pop() if sizes else 1

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Dict:
        return spaces.Dict(
            {
                "input": spaces.Box(0.0, 1.0, (self._channels, self._size, self._size), np.float32),
                "speed": spaces.Box(0.0, 100.0, (1,), np.float32),
                "route": spaces.Box(-1.0e4, 1.0e4, (5,), np.float32),
                "plans": spaces.Discrete(2),
            }
        )

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(self._candidates)

    def agent_id(self, agent: str) -> int:
        """The simulator's agent id of a PettingZoo agent."""
        assert self.drive is not None, "reset() first"
        return self.drive.drivers[self.possible_agents.index(agent)]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = self._next_seed
            self._next_seed += 1
        else:
            self._next_seed = seed + 1
        self.episode_seed = seed
        self.drive = Drive(self.engine, seed, self.n_com, self.others, self.route)
        drivers = len(self.drive.drivers)
        if drivers > len(self.possible_agents):
            raise ValueError(
                f"episode {seed} has {drivers} drivers, more than the "
                f"{len(self.possible_agents)} this environment was made for"
            )
        self.agents = self.possible_agents[:drivers]
        return self._observations(), self._infos()

    def step(self, actions: dict[str, int]):
        assert self.drive is not None, "reset() first"
        picks = {}
        for agent in self.agents:
            a = self.agent_id(agent)
            if self.drive.observe(a)["plans"]:
                if agent not in actions:
                    raise ValueError(f"{agent} plans at frame {self.drive.frame} but has no action")
                picks[a] = int(actions[agent])
        self.drive.step(picks)
        done = self.drive.finished
        rewards = dict.fromkeys(self.agents, 0.0)
        infos = self._infos()
        if done:
            for agent, outcome in zip(self.agents, outcomes(self.drive)):
                rewards[agent] = float(outcome["score"])
                infos[agent]["outcome"] = outcome
            observations = {agent: self._empty() for agent in self.agents}
        else:
            observations = self._observations()
        terminations = dict.fromkeys(self.agents, False)
        truncations = dict.fromkeys(self.agents, done)
        if done:
            self.agents = []
        return observations, rewards, terminations, truncations, infos

    def mate_actions(self, planner: str = "mate") -> dict[str, int]:
        """What `planner` (any of `Engine.drivers()`) would choose now, for each agent that
        plans: the Rust evaluation's own choice, exchange and fusion included."""
        assert self.drive is not None, "reset() first"
        chosen = self.drive.choices(planner)
        return {
            agent: chosen[self.agent_id(agent)]
            for agent in self.agents
            if self.agent_id(agent) in chosen
        }

    def _empty(self) -> dict[str, Any]:
        return {
            "input": np.zeros((self._channels, self._size, self._size), np.float32),
            "speed": np.zeros(1, np.float32),
            "route": np.zeros(5, np.float32),
            "plans": 0,
        }

    def _observation(self, agent: str) -> dict[str, Any]:
        view = self.drive.observe(self.agent_id(agent))
        obs = self._empty()
        if view["input"] is not None:
            obs["input"] = view["input"]
        obs["speed"][0] = view["speed"]
        if view["route"] is not None:
            obs["route"][:] = view["route"]
        obs["plans"] = int(view["plans"])
        return obs

    def _observations(self) -> dict[str, dict[str, Any]]:
        return {agent: self._observation(agent) for agent in self.agents}

    def _infos(self) -> dict[str, dict[str, Any]]:
        frame = self.drive.frame
        return {agent: {"frame": frame, "agent_id": self.agent_id(agent)} for agent in self.agents}

    def close(self):
        self.drive = None


class SingleDriverEnv(gymnasium.Env):
    """One driver of a `DrivingEnv` as a Gymnasium environment; the other drivers take
    `others_planner`'s choices ("mate" by default). Observation, action and reward are the
    driver's in `DrivingEnv`."""

    metadata = {"render_modes": []}

    def __init__(self, scenario: Scenario | str, *, driver: int = 0, others_planner: str = "mate", **kwargs):
        self.env = DrivingEnv(scenario, **kwargs)
        self.agent = self.env.possible_agents[driver]
        self.others_planner = others_planner
        self.observation_space = self.env.observation_space(self.agent)
        self.action_space = self.env.action_space(self.agent)
        self.render_mode = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        observations, infos = self.env.reset(seed=seed, options=options)
        return observations[self.agent], infos[self.agent]

    def step(self, action):
        actions = self.env.mate_actions(self.others_planner)
        actions[self.agent] = int(action)
        observations, rewards, terminations, truncations, infos = self.env.step(actions)
        return (
            observations[self.agent],
            rewards[self.agent],
            terminations[self.agent],
            truncations[self.agent],
            infos[self.agent],
        )

    def close(self):
        self.env.close()
