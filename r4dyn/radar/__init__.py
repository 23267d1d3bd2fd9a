"""Radar processing of R4Dyn (3DV 2021): weak supervision targets and sparse radar input.

Pipeline (paper section 3.2 and 3.4, supplementary):
- accumulate: Doppler-compensated accumulation of sweeps into the reference frame, projection.
- filters: clutter removal (per-box min depth + beta), object-focused filtering, 2-D boxes from 3-D.
- expand: duplication, bilateral pixel-radar association, binary map W, argmax association.
- targets: depth-gradient-preserving pseudo ground truth and the weak radar loss (torch).
- image: sliding-window min-pooling and the sparse radar depth image used as network input.

r4dyn.radar.targets (torch) is not imported here, so the numpy preparation stays torch-free.
"""

from r4dyn.radar.accumulate import (
    INPUT_SWEEP_OFFSETS,
    NUM_INPUT_SWEEPS,
    NUM_SUPERVISION_SWEEPS,
    SUPERVISION_SWEEP_OFFSETS,
    AccumulatedRadar,
    ProjectedRadar,
    Sweep,
    accumulate_sweeps,
    compensate_sweep,
    detection_keep_mask,
    nuscenes_radar_sweeps,
    project_radar,
)
from r4dyn.radar.expand import (
    AssociationMaps,
    bilateral_association,
    domain_sigmas,
    duplicate_points,
    point_maps,
    prepare_supervision,
    rgb_to_intensity,
)
from r4dyn.radar.filters import (
    DETECTOR_SUPERVISION_CLASSES,
    SUPERVISION_CATEGORY_PREFIXES,
    clutter_removal,
    detector_boxes_2d,
    filter_radar,
    is_detector_supervision_class,
    is_supervision_category,
    object_focus,
    parse_boxes_file,
    points_in_boxes,
    project_boxes_2d,
)
from r4dyn.radar.image import minpool_filter, radar_input_depth, sparse_depth_image, window_starts
from r4dyn.radar.modes import MODES, SUPERVISION_MODES, SupervisionMode, supervision_mode

__all__ = [
    "DETECTOR_SUPERVISION_CLASSES",
    "INPUT_SWEEP_OFFSETS",
    "NUM_INPUT_SWEEPS",
    "NUM_SUPERVISION_SWEEPS",
    "SUPERVISION_CATEGORY_PREFIXES",
    "MODES",
    "SUPERVISION_MODES",
    "SupervisionMode",
    "supervision_mode",
    "SUPERVISION_SWEEP_OFFSETS",
    "AccumulatedRadar",
    "AssociationMaps",
    "ProjectedRadar",
    "Sweep",
    "accumulate_sweeps",
    "bilateral_association",
    "clutter_removal",
    "compensate_sweep",
    "detection_keep_mask",
    "detector_boxes_2d",
    "domain_sigmas",
    "duplicate_points",
    "filter_radar",
    "is_detector_supervision_class",
    "is_supervision_category",
    "minpool_filter",
    "nuscenes_radar_sweeps",
    "object_focus",
    "parse_boxes_file",
    "point_maps",
    "points_in_boxes",
    "prepare_supervision",
    "project_boxes_2d",
    "project_radar",
    "radar_input_depth",
    "rgb_to_intensity",
    "sparse_depth_image",
    "window_starts",
]
