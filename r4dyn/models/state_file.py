"""Reading a ``.pth`` file of network weights (a ``state_dict``), with one error for every way it can be bad.

Both foreign weight layouts we load (torchvision's ImageNet ResNet-18, Monodepth2's four files) are plain
``state_dict`` pickles; ``weights_only=True`` refuses arbitrary code in them.
"""

from __future__ import annotations

from pathlib import Path

import torch
from torch import Tensor

from simradar.errors import UserError

__all__ = ["read_state_dict"]


def read_state_dict(path: str | Path, what: str) -> dict[str, Tensor]:
    """The tensors of the weights file ``path`` (a ``{"state_dict": ...}`` wrapper is unwrapped).

    Raises:
        UserError: naming ``path`` and ``what`` (e.g. "ImageNet checkpoint") when the file is missing, cannot be
            unpickled, or does not hold a dict of tensors.
    """
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{what} not found", path)
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # any unpickling failure is the file's fault, reported against it in one line
        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0][:160]
        raise UserError(f"cannot read {what} ({type(exc).__name__}: {first})", path) from None
    if isinstance(state, dict) and isinstance(state.get("state_dict"), dict):
        state = state["state_dict"]
    if not isinstance(state, dict):
        raise UserError(f"{what} does not hold a state_dict", path)
    return dict(state)
