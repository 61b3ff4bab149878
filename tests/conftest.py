import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
warnings.filterwarnings("ignore", message="First-class function type feature is experimental")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)


@pytest.fixture(autouse=True)
def _no_measured_rates():
    """Every test starts with no measured loop speed, so a run's first chunk is
    ``FIRST_CHUNK`` steps (``tvic.simulation._RATES``; ``test_engine`` tests the memo)."""
    import sys

    sim = sys.modules.get("tvic.simulation")
    if sim is not None:
        sim._RATES.clear()
    yield
