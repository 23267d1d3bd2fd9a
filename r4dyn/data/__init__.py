"""Training data for the R4Dyn stack: nuScenes CAM_FRONT triplets, sample keys, image transforms."""

from r4dyn.data import sample
from r4dyn.data.nuscenes import NuScenesDepth, pose_matrix, scene_splits

__all__ = ["NuScenesDepth", "pose_matrix", "sample", "scene_splits"]
