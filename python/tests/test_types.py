"""The types under the environment: ground truth, the forecaster and an episode's views."""

from pathlib import Path

import numpy as np

import mate

ROOT = Path(__file__).resolve().parents[2]
MODEL = str(ROOT / "models" / "forecaster.onnx")
SCENARIO = str(ROOT / "scenarios" / "blind_corner.yaml")


def test_ground_truth_is_the_same_for_a_seed_and_differs_across_seeds():
    sc = mate.Scenario.load(SCENARIO)
    a, b, c = (mate.ground_truth(sc, s) for s in (4, 4, 5))
    assert a["poses"].ndim == 3 and a["poses"].shape[2] == 3
    assert len(a["lengths"]) == a["poses"].shape[0] == len(a["widths"])
    assert np.array_equal(a["poses"], b["poses"])
    assert not np.array_equal(a["poses"], c["poses"])


def test_overrides_change_the_scenario():
    sc = mate.Scenario.load(SCENARIO, ["communication.n_com=[2]"])
    assert sc.n_com == [2]


def test_the_forecaster_gives_class_probabilities_of_a_drivers_input():
    sc = mate.Scenario.load(SCENARIO)
    drive = mate.Drive(mate.Engine(sc, MODEL), 500_002, max(sc.n_com))
    inputs = []
    while not drive.finished and len(inputs) < 3:
        for agent in drive.drivers:
            view = drive.observe(agent)
            if view["input"] is not None:
                assert view["input"].shape == (2 * sc.t_past, sc.grid_size, sc.grid_size)
                inputs.append(view["input"])
        drive.step(drive.choices("mate"))
    assert len(inputs) >= 3
    batch = np.stack(inputs[:3])
    forecaster = mate.Forecaster(MODEL, sc, batch=3)
    p = forecaster.predict(batch)
    assert p.shape == (3, sc.t_future, 3, sc.grid_size, sc.grid_size)
    assert np.allclose(p.sum(axis=2), 1.0, atol=1e-4)
    # A batch of one gives each sample's own forecast.
    one = mate.Forecaster(MODEL, sc).predict(batch[1:2])
    assert np.allclose(one[0], p[1], atol=1e-5)
