"""What the tests share: the repository's paths, and its release binaries for the parity
tests (built by `cargo build --release`; without them those tests are skipped, and with
MATE_REQUIRE_PARITY set, as CI sets it, they fail)."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
MODEL = str(ROOT / "models" / "forecaster.onnx")


def scenario(family):
    return str(ROOT / "scenarios" / f"{family}.yaml")


def release_binary(name):
    path = Path(os.environ.get("MATE_BIN_DIR", ROOT / "target" / "release")) / name
    if not path.exists():
        if os.environ.get("MATE_REQUIRE_PARITY"):
            pytest.fail(f"{path}: no such binary (cargo build --release)")
        pytest.skip(f"{path} is not built (cargo build --release)")
    return path
