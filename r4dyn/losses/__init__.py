"""R4Dyn loss terms: photometric (SSIM + L1, min reprojection, automask), smoothness, velocity, radar, total."""

from r4dyn.losses.lidar import lidar_l1_loss
from r4dyn.losses.photometric import min_reprojection, photometric_error, ssim, ssim_loss
from r4dyn.losses.radar import radar_loss
from r4dyn.losses.smoothness import smoothness
from r4dyn.losses.total import LossWeights, combine_losses, disp_to_depth, total_loss
from r4dyn.losses.velocity import velocity_loss

__all__ = [
    "LossWeights",
    "combine_losses",
    "disp_to_depth",
    "lidar_l1_loss",
    "min_reprojection",
    "photometric_error",
    "radar_loss",
    "smoothness",
    "ssim",
    "ssim_loss",
    "total_loss",
    "velocity_loss",
]
