"""The nuScenes -> KITTI transfer study (scripts arrive with the evaluation issue)."""
