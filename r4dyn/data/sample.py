"""Keys of one training sample produced by :class:`r4dyn.data.nuscenes.NuScenesDepth`.

Every item is a ``dict[str, Tensor | str]``; after the default ``DataLoader`` collation tensors gain a
leading batch dimension ``B`` and strings become lists of ``B`` strings.

=====================  ============  =======  ====================================================================
key                    shape         dtype    meaning (frame, units)
=====================  ============  =======  ====================================================================
``image``              (3, H, W)     float32  target frame ``I_t`` (CAM_FRONT), RGB in [0, 1], resized (and flipped)
``image_prev``         (3, H, W)     float32  previous CAM_FRONT sample_data ``I_{t-1}``, same processing
``image_next``         (3, H, W)     float32  next CAM_FRONT sample_data ``I_{t+1}``, same processing
``image_aug``          (3, H, W)     float32  ``image`` after colour jitter (network input; equals ``image``
                                              when augmentation is off)
``K``                  (3, 3)        float32  intrinsics at the network resolution ``(W, H)``, pixels; pixel
                                              centres at integer coordinates (see ``r4dyn.geometry``)
``translation_prev``   (3,)          float32  position of the t-1 camera in the target camera frame (x right,
                                              y down, z forward), metres, from ego poses + calibration
``translation_next``   (3,)          float32  position of the t+1 camera in the target camera frame, metres
``condition``          str                    ``'day-clear'`` | ``'rain'`` | ``'night'`` (scene description)
``sample_token``       str                    token of the target CAM_FRONT ``sample_data`` record
=====================  ============  =======  ====================================================================

Radar keys, present only when the dataset is built with ``radar_supervision=True`` (the first five) or
``radar_input=True`` (``radar_image``); every item then has them with these fixed shapes (an item without radar
data has an all-False mask, no valid boxes and an all-zero radar image):

=======================  ============  =======  ==================================================================
key                      shape         dtype    meaning (frame, units)
=======================  ============  =======  ==================================================================
``radar_source_pixel``   (H, W)        int64    flat index ``row * W + col`` of the radar pixel ``r_j(p)``
                                                associated with pixel ``p`` (``-1`` where ``radar_mask`` is False)
``radar_depth``          (H, W)        float32  depth ``d_j(p)`` of that radar point, camera z, metres (0 = none)
``radar_mask``           (H, W)        bool     binary association map ``W(p)`` of the weak supervision
``boxes``                (M_max, 4)    float32  2-D boxes ``[u0, v0, u1, v1]`` of the supervising objects
                                                (vehicle.*, human.pedestrian.*) at the network resolution, pixel
                                                ``(i, j)`` centred at ``(i, j)`` (the toolkit's one convention,
                                                :data:`simradar.geometry.PIXEL_CENTRE`); zero rows = padding
``boxes_valid``          (M_max,)      bool     which rows of ``boxes`` hold a box (``M_max = 32`` by default)
``radar_image``          (1, H, W)     float32  sparse radar depth input (4 sweeps t-3..t0, min-pooled), metres,
                                                0 = no radar point
=======================  ============  =======  ==================================================================

The supervision maps use 7 RADAR_FRONT sweeps t-3..t+3 around the radar record nearest in time to the target
camera record (fewer at scene ends), accumulated in that radar frame, projected with ``K`` and filtered with the
boxes (:func:`r4dyn.radar.prepare_supervision` on the un-jittered target intensities). With a horizontal flip all
radar maps and the boxes are mirrored with the images (``col -> W - 1 - col``, ``u -> W - 1 - u``).

``H, W`` are the network resolution (default 576x320, width x height). With a horizontal flip the images are
mirrored, ``c_x -> W - 1 - c_x`` and the x component of both translations changes sign (mirrored world);
only the translation norms enter the velocity loss.
"""

from __future__ import annotations

IMAGE = "image"
IMAGE_PREV = "image_prev"
IMAGE_NEXT = "image_next"
IMAGE_AUG = "image_aug"
K = "K"
TRANSLATION_PREV = "translation_prev"
TRANSLATION_NEXT = "translation_next"
CONDITION = "condition"
SAMPLE_TOKEN = "sample_token"

RADAR_SOURCE_PIXEL = "radar_source_pixel"
RADAR_DEPTH = "radar_depth"
RADAR_MASK = "radar_mask"
BOXES = "boxes"
BOXES_VALID = "boxes_valid"
RADAR_IMAGE = "radar_image"
#: Default number of box rows ``M_max`` of ``boxes`` / ``boxes_valid``.
#: Keys of the ablation modes: the association value ``w`` on the mask (0 elsewhere), (H, W) float32, with
#: ``supervision_mode='bilateral'``; the projected LIDAR_TOP sweep of a key frame, (1, H, W) float32 metres (0 = no
#: point; all zero for camera sweeps), with ``lidar_supervision``.
RADAR_WEIGHT = "radar_weight"
LIDAR_DEPTH = "lidar_depth"

MAX_BOXES = 32

#: How a horizontal flip (``col -> W - 1 - col``) changes each key (the dataset base applies these,
#: :func:`r4dyn.data.transforms.flip_item`): ``mirror`` the last axis; ``intrinsics`` ``c_x -> W - 1 - c_x``;
#: ``translation`` negate x (mirrored world); ``source_pixel`` remap the flat index of the mirrored pixel;
#: ``boxes`` ``u -> W - 1 - u`` on the valid rows; keys not listed are unchanged.
FLIP_RULES = {
    IMAGE: "mirror", IMAGE_PREV: "mirror", IMAGE_NEXT: "mirror", K: "intrinsics",
    TRANSLATION_PREV: "translation", TRANSLATION_NEXT: "translation",
    RADAR_DEPTH: "mirror", RADAR_MASK: "mirror", RADAR_IMAGE: "mirror", RADAR_WEIGHT: "mirror",
    LIDAR_DEPTH: "mirror", RADAR_SOURCE_PIXEL: "source_pixel", BOXES: "boxes",
}
#: Keys added with ``radar_supervision=True``.
RADAR_SUPERVISION_KEYS = (RADAR_SOURCE_PIXEL, RADAR_DEPTH, RADAR_MASK, BOXES, BOXES_VALID)
#: Keys added with ``radar_input=True``.
RADAR_INPUT_KEYS = (RADAR_IMAGE,)

#: Tensor keys (value shape given the network size ``(W, H)``), in documentation order.
TENSOR_KEYS = (IMAGE, IMAGE_PREV, IMAGE_NEXT, IMAGE_AUG, K, TRANSLATION_PREV, TRANSLATION_NEXT)
#: String keys.
STRING_KEYS = (CONDITION, SAMPLE_TOKEN)
ALL_KEYS = TENSOR_KEYS + STRING_KEYS

#: Conditions, from the lower-cased ``scene.description`` ('night' wins over 'rain').
CONDITIONS = ("day-clear", "rain", "night")


def expected_shapes(size_wh: tuple[int, int]) -> dict[str, tuple[int, ...]]:
    """Shape of every tensor key for a network size ``(W, H)``."""
    w, h = size_wh
    img = (3, h, w)
    return {
        IMAGE: img,
        IMAGE_PREV: img,
        IMAGE_NEXT: img,
        IMAGE_AUG: img,
        K: (3, 3),
        TRANSLATION_PREV: (3,),
        TRANSLATION_NEXT: (3,),
    }


def radar_expected(size_wh: tuple[int, int], max_boxes: int = MAX_BOXES) -> dict[str, tuple[tuple[int, ...], str]]:
    """``{key: (shape, torch dtype name)}`` of the radar keys for a network size ``(W, H)``."""
    w, h = size_wh
    return {
        RADAR_SOURCE_PIXEL: ((h, w), "int64"),
        RADAR_DEPTH: ((h, w), "float32"),
        RADAR_MASK: ((h, w), "bool"),
        BOXES: ((max_boxes, 4), "float32"),
        BOXES_VALID: ((max_boxes,), "bool"),
        RADAR_IMAGE: ((1, h, w), "float32"),
    }


def condition_of(description: str) -> str:
    """'night' or 'rain' when that substring occurs in the lower-cased description, else 'day-clear'."""
    d = description.lower()
    if "night" in d:
        return "night"
    if "rain" in d:
        return "rain"
    return "day-clear"
