"""Suite metrics from Python: the figures and tables `coordinator eval` writes, and the
closed-loop figures of a policy driven through the environment.

`evaluate` and `drive_suite` run a family's suite here (its held-out seeds by default) and
return what `coordinator eval` (`--closed-loop OTHERS`) writes to result.json, with its
tables. `summarize` takes outcomes of episodes driven by any policy, e.g. a learned one
through `DrivingEnv`, and gives them as a row of the closed-loop drive table, so the policy
is measured as every planner in the tables is.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any, Callable, Iterable

from . import _mate
from ._mate import Engine


@dataclass(frozen=True)
class Suite:
    """A suite's figures, as result.json holds them, and its tables in markdown by the name
    of their file (`collisions`, `headroom`, … open loop; `drive`, `paired` closed loop)."""

    result: dict[str, Any]
    tables: dict[str, str]


Progress = Callable[[int, int], None]


def evaluate(
    engine: Engine,
    seeds: Iterable[int] | None = None,
    *,
    threads: int | None = None,
    progress: Progress | None = None,
) -> Suite:
    """The open-loop suite on `seeds`: every planner at every n_com of the sweep.
    `progress(done, total)` is called as episodes finish; threads default to every core."""
    result, tables = _mate.evaluate_suite(
        engine, None if seeds is None else list(seeds), threads=threads, progress=progress
    )
    return Suite(json.loads(result), tables)


def drive_suite(
    engine: Engine,
    seeds: Iterable[int] | None = None,
    *,
    others: str = "reactive",
    route: bool = True,
    threads: int | None = None,
    progress: Progress | None = None,
) -> Suite:
    """The closed-loop suite on `seeds`: every planner driving at every n_com of the sweep,
    the others `others` ("non-reactive", "reactive" or "reserving"); `route=False` is the
    route-rule ablation."""
    result, tables = _mate.drive_suite(
        engine,
        None if seeds is None else list(seeds),
        others=others,
        route=route,
        threads=threads,
        progress=progress,
    )
    return Suite(json.loads(result), tables)


def summarize(episodes: Iterable[Iterable[dict[str, Any]]]) -> dict[str, Any]:
    """The figures of drivers' outcomes, one list per episode (`mate.outcomes(drive)`, or the
    `outcome` of each driver's last info in `DrivingEnv`): `summary` (drivers, collisions,
    at-fault collisions, successes, mean route completion, mean driving score, …),
    `score_interval` (95 %, resampling episodes) and `kinds` (first collisions by class:
    active-front, stopped-track, active-lateral, active-rear, stopped-ego)."""
    return json.loads(_mate.summarize_json(json.dumps([list(e) for e in episodes])))
