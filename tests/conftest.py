import os
import warnings

import numpy as np
import pytest

os.environ.setdefault("MPLBACKEND", "Agg")
warnings.filterwarnings("ignore", message="First-class function type feature is experimental")


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
