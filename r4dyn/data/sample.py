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


def condition_of(description: str) -> str:
    """'night' or 'rain' when that substring occurs in the lower-cased description, else 'day-clear'."""
    d = description.lower()
    if "night" in d:
        return "night"
    if "rain" in d:
        return "rain"
    return "day-clear"
