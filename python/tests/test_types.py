"""The types under the environment: ground truth, the forecaster and an episode's views."""

import numpy as np
import pytest

from repo import MODEL, scenario

import mate

SCENARIO = scenario("blind_corner")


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
            assert view["hits"].shape == (sc.grid_size, sc.grid_size)
            if view["input"] is not None:
                assert view["input"].shape == (2 * sc.t_past, sc.grid_size, sc.grid_size)
                # Channel 2k holds frame k's hits in the current grid; k = T⁻ − 1 is now.
                assert np.array_equal(view["input"][2 * (sc.t_past - 1)], view["hits"])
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


def test_a_peers_reply_computed_in_python_is_the_one_the_driver_receives():
    # Forecast, maps and sampling through the package, against the exchange's own reply of
    # each peer that drives (no self-exclusion: `no-exclusion`'s replies; f32 on the wire).
    sc = mate.Scenario.load(SCENARIO)
    engine = mate.Engine(sc, MODEL, reply_encoding="f32")
    drive = mate.Drive(engine, 500_002, max(sc.n_com))
    forecaster = mate.Forecaster(MODEL, sc)
    compared = 0
    while not drive.finished and compared < 5:
        replies = drive.replies("no-exclusion")
        poses = drive.poses()
        for ego, got in replies.items():
            dictionary = mate.Dictionary(drive.observe(ego)["speed"])
            assert dictionary.candidates == got["costs"].shape[1]
            for row, peer in enumerate(got["from"][1:], start=1):
                if peer not in drive.drivers or drive.observe(peer)["input"] is None:
                    continue
                forecast = forecaster.predict(drive.observe(peer)["input"][None])[0]
                maps = mate.Maps(forecast, sc)
                c, u = maps.sample(dictionary, tuple(poses[ego]), tuple(poses[peer]))
                assert np.allclose(c, got["costs"][row], atol=1e-6)
                assert np.allclose(u, got["entropies"][row], atol=1e-6)
                compared += 1
        drive.step(drive.choices("mate"))
    assert compared >= 5


def test_a_dictionary_and_maps_have_their_shapes():
    sc = mate.Scenario.load(SCENARIO)
    d = mate.Dictionary(8.0)
    assert d.poses().shape == (d.candidates, d.waypoints, 3)
    empty = np.zeros((sc.t_future, 3, sc.grid_size, sc.grid_size), np.float32)
    empty[:, 0] = 1.0  # certainly free
    maps = mate.Maps(empty, sc)
    assert maps.cost().shape == maps.entropy().shape == (sc.t_future, sc.grid_size, sc.grid_size)
    assert maps.cost().max() == 0.0
    c, u = maps.sample(d, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert c.shape == u.shape == (d.candidates, d.waypoints)
    with pytest.raises(ValueError, match="occupancy"):
        mate.Maps(empty, sc, "everything")


def test_a_drivers_segmentation_draws_itself_at_the_centre_and_the_vehicles_it_sees():
    sc = mate.Scenario.load(SCENARIO)
    drive = mate.Drive(mate.Engine(sc, MODEL), 500_002, max(sc.n_com), forecast=False)
    lengths, widths = (mate.ground_truth(sc, 500_002)[k] for k in ("lengths", "widths"))
    centre = sc.grid_size // 2
    seen = 0
    while not drive.finished:
        for agent in drive.drivers:
            view = drive.observe(agent)
            seg = view["segmentation"]
            assert seg.shape == (sc.grid_size, sc.grid_size) and set(np.unique(seg)) <= {0, 1, 2}
            # Its own footprint, about length × width, around the grid's centre.
            ego = np.argwhere(seg == 1)
            area = lengths[agent] * widths[agent] / sc.cell_size**2
            assert 0.6 * area <= len(ego) <= 1.6 * area
            assert np.abs(ego - centre).max() <= lengths[agent] / sc.cell_size
            assert agent not in view["visible"] and len(view["scan"]) > 0
            if np.any((view["hits"] == 1) & (seg == 2)):
                assert view["visible"]
                seen += 1
        drive.step(dict.fromkeys(drive.drivers, 0))
    assert seen > 0
