import numpy as np
import pytest

from allocator import load_vehicle
from tests.helpers import VEHICLE_PATH


@pytest.fixture(scope="session")
def vehicle():
    return load_vehicle(VEHICLE_PATH)


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)
