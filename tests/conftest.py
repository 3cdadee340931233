from pathlib import Path

import numpy as np
import pytest

from allocator import load_vehicle

ROOT = Path(__file__).resolve().parents[1]
VEHICLE_PATH = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle(VEHICLE_PATH)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
