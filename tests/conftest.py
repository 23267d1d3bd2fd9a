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
def synth_root(tmp_path_factory) -> Path:
    """One tiny synthetic nuScenes dataroot (1 clear scene of 3 s, seed 0, version v1.0-synth), generated once per
    test process and shared by the r4dyn tests; tests must treat it as read-only."""
    from simradar.synth.dataset import synthesize

    out = tmp_path_factory.mktemp("tiny_nuscenes")
    synthesize(out, "nuscenes", 1, 3.0, 0, "tiny", ("clear",))
    return out / "nuscenes"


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
