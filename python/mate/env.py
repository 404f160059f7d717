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
# ln 3, the entropy of a uniform {null, ego, allo} (mate_planner::entropy::MAX_ENTROPY), with
# float32 rounding room.
MAX_ENTROPY = float(np.float32(np.log(3.0))) + 1e-4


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
              did not forecast this frame; absent with `forecast=False`);
      speed   float32 [1]: its odometry speed, m/s;
      route   float32 [5]: start x, start y, goal x, goal y (m), cruise speed (m/s);
      plans   0 or 1: whether it picks a candidate this frame;
    with `replies=True` also
      replies a dict: `costs` and `entropies` float32 [n_com, K, W], row s the reply of the
              communicating vehicle in slot s (`env.drive.communicating`; its own in its
              slot) as mate fuses it, and `received` [n_com], 1 where that row holds one.
    Action: a candidate's index in the dictionary of its speed.

    With `forecast=False` no vehicle forecasts: the observation has no `input`, and of the
    planners only keep-speed and the oracle can give `mate_actions`. For policies that need
    no forecast.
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
        forecast: bool = True,
        replies: bool = False,
    ):
        if replies and not forecast:
            raise ValueError("replies need forecasts: give forecast=True")
        self.scenario = _scenario(scenario, overrides or [])
        self.engine = engine or Engine(self.scenario, model, forecaster)
        self.n_com = n_com if n_com is not None else max(self.scenario.n_com)
        self.others = others
        self.route = route
        self.forecast = forecast
        self.replies = replies
        self.render_mode = None
        self._next_seed = first_seed
        probe = Drive(self.engine, first_seed, self.n_com, others, route, forecast)
        self.possible_agents = [f"driver_{i}" for i in range(len(probe.drivers))]
        self._candidates, self._waypoints = self._dictionary_size(probe)
        self._slots = len(probe.communicating)
        self._channels = 2 * self.scenario.t_past
        self._size = self.scenario.grid_size
        self._input_shape = (self._channels, self._size, self._size)
        self.drive: Drive | None = None
        self.agents: list[str] = []

    @staticmethod
    def _dictionary_size(drive: Drive) -> tuple[int, int]:
        sizes = {(v["candidates"], v["waypoints"]) for v in map(drive.observe, drive.drivers)}
        if len(sizes) > 1:
            raise ValueError(f"the drivers' dictionaries differ in size: {sorted(sizes)}")
        return sizes.pop() if sizes else (1, 1)

    @functools.lru_cache(maxsize=None)
    def observation_space(self, agent: str) -> spaces.Dict:
        fields = {
            "speed": spaces.Box(0.0, 100.0, (1,), np.float32),
            "route": spaces.Box(-1.0e4, 1.0e4, (5,), np.float32),
            "plans": spaces.Discrete(2),
        }
        if self.forecast:
            fields["input"] = spaces.Box(0.0, 1.0, self._input_shape, np.float32)
        if self.replies:
            shape = (self._slots, self._candidates, self._waypoints)
            fields["replies"] = spaces.Dict(
                {
                    "costs": spaces.Box(0.0, 1.0, shape, np.float32),
                    "entropies": spaces.Box(0.0, MAX_ENTROPY, shape, np.float32),
                    "received": spaces.MultiBinary(self._slots),
                }
            )
        return spaces.Dict(fields)

    @functools.lru_cache(maxsize=None)
    def action_space(self, agent: str) -> spaces.Discrete:
        return spaces.Discrete(self._candidates)

    def agent_id(self, agent: str) -> int:
        """The simulator's agent id of a PettingZoo agent."""
        assert self.drive is not None, "reset() first"
        return self._id_of[agent]

    def reset(self, seed: int | None = None, options: dict | None = None):
        if seed is None:
            seed = self._next_seed
            self._next_seed += 1
        else:
            self._next_seed = seed + 1
        self.episode_seed = seed
        self.drive = Drive(self.engine, seed, self.n_com, self.others, self.route, self.forecast)
        drivers = len(self.drive.drivers)
        if drivers > len(self.possible_agents):
            raise ValueError(
                f"episode {seed} has {drivers} drivers, more than the "
                f"{len(self.possible_agents)} this environment was made for"
            )
        self.agents = self.possible_agents[:drivers]
        self._ids = list(self.drive.drivers)
        self._id_of = dict(zip(self.agents, self._ids))
        return self._observations(), self._infos()

    def step(self, actions: dict[str, int]):
        assert self.drive is not None, "reset() first"
        picks = {}
        for agent, a, plans in zip(self.agents, self._ids, self._plans):
            if plans:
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
        return {agent: chosen[a] for agent, a in zip(self.agents, self._ids) if a in chosen}

    def _empty(self) -> dict[str, Any]:
        obs = {
            "speed": np.zeros(1, np.float32),
            "route": np.zeros(5, np.float32),
            "plans": 0,
        }
        if self.forecast:
            obs["input"] = np.zeros(self._input_shape, np.float32)
        if self.replies:
            obs["replies"] = self._replies(None, {})
        return obs

    def _observations(self) -> dict[str, dict[str, Any]]:
        views = self.drive.observe_all()
        self._plans = views["plans"]
        inputs = views["input"]
        if self.forecast and inputs is None:
            # No driver forecast this frame: zeros, new ones at every call (Gymnasium's rule).
            inputs = np.zeros((len(self.agents), *self._input_shape), np.float32)
        replies = self.drive.replies("mate") if self.replies else {}
        slot_of = {v: s for s, v in enumerate(self.drive.communicating)}
        out = {}
        for i, agent in enumerate(self.agents):
            obs = {
                "speed": views["speed"][i : i + 1],
                "route": views["route"][i],
                "plans": int(views["plans"][i]),
            }
            if self.forecast:
                obs["input"] = inputs[i]
            if self.replies:
                obs["replies"] = self._replies(replies.get(self._ids[i]), slot_of)
            out[agent] = obs
        return out

    def _replies(self, got: dict | None, slot_of: dict[int, int]) -> dict[str, np.ndarray]:
        shape = (self._slots, self._candidates, self._waypoints)
        r = {
            "costs": np.zeros(shape, np.float32),
            "entropies": np.zeros(shape, np.float32),
            "received": np.zeros(self._slots, np.int8),
        }
        for row, contributor in enumerate(got["from"] if got else []):
            s = slot_of[contributor]
            r["costs"][s] = got["costs"][row]
            r["entropies"][s] = got["entropies"][row]
            r["received"][s] = 1
        return r

    def _infos(self) -> dict[str, dict[str, Any]]:
        frame = self.drive.frame
        return {agent: {"frame": frame, "agent_id": a} for agent, a in zip(self.agents, self._ids)}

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
