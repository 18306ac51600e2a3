import numpy as np
import pytest
from hypothesis import settings

# Property tests draw the same examples on every run, so CI is not flaky.
settings.register_profile("lscbench", derandomize=True, deadline=None, max_examples=60)
settings.load_profile("lscbench")

SMALL_SMOKE = ["n_antennas=4", "n_uavs=2", "n_slots=20", "uav_speed=20"]
"""The overrides of the regression reference small-smoke's scenario: missions fit its 20 slots, and the oracle and
the learners run on it in seconds."""


@pytest.fixture
def rng():
    return np.random.default_rng(20261213)


def random_complex(rng, shape):
    return rng.standard_normal(shape) + 1j * rng.standard_normal(shape)
