"""Scale-aware initialisation: start the depth and pose heads near metric values (an option; off = Monodepth2).

Monodepth2's heads start wherever their random weights put them: the sigmoid disparity near 0.5, i.e. a depth of
``1 / (1/max + (1/min - 1/max) / 2)`` ~ 0.2 m for the 0.1-100 m range, and translations of a few millimetres per
frame (``0.01 x`` a zero-mean conv output). True driving scenes are ~10 m deep and the camera moves ~1 m per
frame, so the photometric loss first has to grow both by two orders of magnitude together; on a small budget it
stalls there (depth and translation scale are only determined jointly, and the loss is flat along that
direction). These two functions move the starting point instead, through the output biases only:

* :func:`init_depth_bias`: every disparity head's bias becomes ``logit(s)`` with ``s`` the sigmoid output whose
  depth is ``depth_m`` under :func:`r4dyn.models.disp_to_depth`; the heads' random weights still spread the
  initial map around that value.
* :func:`init_forward_translation`: the pose head's translation bias along the camera's optical axis (z) becomes
  ``-forward_m / POSE_OUTPUT_SCALE``, so ``T_next_from_t`` starts as a forward motion of ``forward_m`` metres per
  frame (a point ``forward_m`` closer in the next frame) and ``T_prev_from_t`` as its inverse.
"""

from __future__ import annotations

import math

import torch

from r4dyn.models.depth_decoder import DepthDecoder
from r4dyn.models.pose import POSE_OUTPUT_SCALE, PoseDecoder

__all__ = ["depth_to_sigmoid", "init_depth_bias", "init_forward_translation"]


def depth_to_sigmoid(depth_m: float, min_depth: float = 0.1, max_depth: float = 100.0) -> float:
    """The sigmoid output ``s`` in (0, 1) that :func:`r4dyn.models.disp_to_depth` maps to ``depth_m`` metres."""
    if not min_depth < depth_m < max_depth:
        raise ValueError(f"initial depth must lie in ({min_depth}, {max_depth}) m, got {depth_m}")
    return (1.0 / depth_m - 1.0 / max_depth) / (1.0 / min_depth - 1.0 / max_depth)


@torch.no_grad()
def init_depth_bias(decoder: DepthDecoder, depth_m: float, min_depth: float = 0.1, max_depth: float = 100.0) -> None:
    """Set every disparity head's bias so that a zero pre-activation decodes to ``depth_m`` metres (in place)."""
    s = depth_to_sigmoid(depth_m, min_depth, max_depth)
    logit = math.log(s / (1.0 - s))
    for conv in decoder.dispconv.values():
        conv.bias.fill_(logit)


@torch.no_grad()
def init_forward_translation(decoder: PoseDecoder, forward_m: float) -> None:
    """Set the pose head's translation bias to ``(0, 0, -forward_m)`` metres per frame (in place).

    Output channels per predicted frame are ``(axis-angle x, y, z, translation x, y, z)`` before the
    ``POSE_OUTPUT_SCALE`` factor; only the z translation bias changes, the others become 0.
    """
    if not math.isfinite(forward_m) or forward_m < 0:
        raise ValueError(f"initial forward translation must be >= 0 m, got {forward_m}")
    bias = decoder.out.bias.view(decoder.num_frames_to_predict, 6)
    bias.zero_()
    bias[:, 5] = -forward_m / POSE_OUTPUT_SCALE
