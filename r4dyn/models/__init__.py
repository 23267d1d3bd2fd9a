"""Networks of the R4Dyn stack: ResNet-18 encoders, depth decoder, pose network, radar late fusion."""

from r4dyn.models.depth_decoder import DECODER_CHANNELS, DepthDecoder, disp_to_depth
from r4dyn.models.fusion import DepthNet, RadarDepthNet
from r4dyn.models.pose import PoseDecoder, PoseNet, neighbour_poses, rot_from_axisangle, transformation_from_parameters
from r4dyn.models.resnet import ResNet, ResnetEncoder, count_parameters, load_imagenet_weights, resnet18

__all__ = [
    "DECODER_CHANNELS",
    "DepthDecoder",
    "DepthNet",
    "PoseDecoder",
    "PoseNet",
    "RadarDepthNet",
    "ResNet",
    "ResnetEncoder",
    "count_parameters",
    "disp_to_depth",
    "load_imagenet_weights",
    "neighbour_poses",
    "resnet18",
    "rot_from_axisangle",
    "transformation_from_parameters",
]
