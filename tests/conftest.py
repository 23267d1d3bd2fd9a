import os
from pathlib import Path

import pytest


def pytest_configure(config):
    """Under pytest-xdist each worker gets one intra-op thread: n workers x n threads on n cores
    oversubscribes the CPU and made network steps several times slower."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        os.environ.setdefault("OMP_NUM_THREADS", "1")
        try:
            import torch
        except ImportError:
            return
        torch.set_num_threads(1)


@pytest.fixture(scope="session")
def real_data() -> Path:
    """The shared real-data excerpts (R4DYN_REAL_DATA); tests using it skip when unset."""
    root = os.environ.get("R4DYN_REAL_DATA")
    if not root or not Path(root).is_dir():
        pytest.skip("R4DYN_REAL_DATA not set: real-data test skipped")
    return Path(root)


@pytest.fixture(autouse=True)
def _reset_devkit_radar_filters():
    """RadarPointCloud filters are class-level state; never let one test leak into another."""
    yield
    try:
        from nuscenes.utils.data_classes import RadarPointCloud
    except ImportError:
        return
    RadarPointCloud.default_filters()
