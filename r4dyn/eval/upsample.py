"""A depth map at the network size brought to another resolution the way Monodepth2 brings its prediction to the
ground truth's: the disparity resized bilinearly. Shared by evaluation and ``r4dyn predict``."""

from __future__ import annotations

import numpy as np

__all__ = ["upsample_depth"]


def upsample_depth(depth_m: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    """(H, W) depth in metres at the network size -> depth at ``size_wh = (W0, H0)``.

    The disparity ``1 / depth`` is resized bilinearly (``cv2.INTER_LINEAR``: pixel centres at half-integers of
    the continuous image, the same geometry as the area resize that made the network input) and inverted.
    Returns the input unchanged (as float64) when it already has that size.
    """
    import cv2

    d = np.asarray(depth_m, dtype=np.float64)
    w, h = int(size_wh[0]), int(size_wh[1])
    if d.shape == (h, w):
        return d
    disp = cv2.resize(1.0 / np.maximum(d, 1e-6), (w, h), interpolation=cv2.INTER_LINEAR)
    return 1.0 / disp
