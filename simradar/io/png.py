"""One image encoder for every PNG / JPEG the tools write (OpenCV's codecs, channel order BGR as OpenCV's)."""

from __future__ import annotations

import numpy as np

__all__ = ["encode_image"]


def encode_image(img: np.ndarray, ext: str = ".png", params: tuple[int, ...] = ()) -> bytes:
    """The bytes of ``img`` ((H, W) gray / uint16, or (H, W, 3) BGR) encoded as ``ext``; OSError if OpenCV fails."""
    import cv2

    ok, buf = cv2.imencode(ext, img, list(params))
    if not ok:
        raise OSError(f"{ext[1:].upper()} encoding failed")
    return buf.tobytes()
