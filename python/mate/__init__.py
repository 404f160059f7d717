"""MATE, Multi-Agent Trajectory Exchange, from Python: CoBEV-Sim's scenarios and episodes,
the ONNX forecaster as the agent runs it, and closed-loop driving as a PettingZoo
environment. The simulator, the planner and the exchange are the Rust workspace's own code
(the native module `mate._mate`); see python/README.md."""

from ._mate import (
    Dictionary,
    Drive,
    Engine,
    Forecaster,
    Maps,
    Scenario,
    export_samples,
    fuse,
    ground_truth,
    plan_episode,
)
from .env import DrivingEnv, SingleDriverEnv, outcomes
from .suite import Suite, drive_suite, evaluate, summarize

__all__ = [
    "Dictionary",
    "Drive",
    "DrivingEnv",
    "Engine",
    "Forecaster",
    "Maps",
    "Scenario",
    "SingleDriverEnv",
    "Suite",
    "drive_suite",
    "evaluate",
    "export_samples",
    "fuse",
    "ground_truth",
    "outcomes",
    "plan_episode",
    "summarize",
]
