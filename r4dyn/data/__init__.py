"""Training data for the R4Dyn stack: nuScenes CAM_FRONT triplets, KITTI raw triplets, sample keys,
image transforms."""

from r4dyn.data import sample
from r4dyn.data.kitti import KittiDepth
from r4dyn.data.nuscenes import NuScenesDepth, scene_splits

__all__ = ["KittiDepth", "NuScenesDepth", "sample", "scene_splits"]
