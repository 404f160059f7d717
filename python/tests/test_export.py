"""The package's training samples are `sim-server export`'s, byte for byte."""

import subprocess

import numpy as np
import pytest
from repo import ROOT, release_binary, scenario

import mate

CASES = {
    "the shipped model's options": ["--max-per-episode", "120", "--include-static"],
    "every frame, with the prior": ["--stride", "3", "--prior"],
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("family", ["crisscross", "blind_corner"])
def test_samples_equal_sim_server_export(tmp_path, family, case):
    sim_server = release_binary("sim-server")
    flags = CASES[case]
    subprocess.run(
        [str(sim_server), "export", scenario(family), "--episodes", "2", "--seed", "900100",
         "--out", str(tmp_path), *flags],
        check=True, capture_output=True, cwd=ROOT,
    )
    options = {
        "stride": int(flags[flags.index("--stride") + 1]) if "--stride" in flags else 1,
        "max_per_episode": int(flags[flags.index("--max-per-episode") + 1]) if "--max-per-episode" in flags else None,
        "include_static": "--include-static" in flags,
        "prior": "--prior" in flags,
    }
    x, y = mate.export_samples(mate.Scenario.load(scenario(family)), 2, 900100, **options)
    ex, ey = np.load(tmp_path / "X.npy"), np.load(tmp_path / "Y.npy")
    assert len(x) > 0
    assert x.dtype == ex.dtype == np.uint8 and y.dtype == ey.dtype == np.uint8
    assert np.array_equal(x, ex)
    assert np.array_equal(y, ey)


def test_a_zero_stride_is_refused():
    with pytest.raises(ValueError, match="stride"):
        mate.export_samples(mate.Scenario.load(scenario("crisscross")), 1, 900100, stride=0)
