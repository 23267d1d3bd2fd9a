"""The dataset base: a deterministic :meth:`base_item` per index, augmentation owned here for every dataset.

Subclasses (:class:`r4dyn.data.NuScenesDepth`, :class:`r4dyn.data.KittiDepth`) build the un-augmented item;
:meth:`DepthDataset.augment_item` draws the flip and the colour jitter from ``(seed, epoch, index)``
(:func:`r4dyn.data.transforms.item_generator`), mirrors every key by the rules of
:data:`r4dyn.data.sample.FLIP_RULES` and adds ``image_aug`` (the network input).
"""

from __future__ import annotations

import torch
from torch import Tensor
from torch.utils.data import Dataset

from r4dyn.data import sample as S
from r4dyn.data.spec import DataSpec
from r4dyn.data.transforms import color_jitter, flip_item, item_generator, sample_jitter

__all__ = ["DepthDataset"]


class DepthDataset(Dataset):
    """Items ``augment_item(base_item(i), i)``; ``spec`` fixed at construction, ``set_epoch`` per epoch."""

    spec: DataSpec
    epoch: int = 0

    def base_item(self, index: int) -> dict[str, Tensor | str]:
        raise NotImplementedError

    def summary(self) -> str:
        return f"{type(self).__name__}: {len(self)} items"

    def set_epoch(self, epoch: int) -> None:
        """Select the augmentation draw of this epoch (items are a function of ``(seed, epoch, index)``)."""
        self.epoch = int(epoch)

    @property
    def size_wh(self) -> tuple[int, int]:
        return self.spec.size_wh

    def augment_item(self, item: dict[str, Tensor | str], index: int, seed: int | None = None,
                     epoch: int | None = None) -> dict[str, Tensor | str]:
        """The training item of a :meth:`base_item`: ``image_aug`` added and, with ``spec.augment``, the flip and
        colour jitter of ``(seed, epoch, index)`` applied (default: the spec's seed and the current epoch)."""
        if not self.spec.augment:
            return {**item, S.IMAGE_AUG: item[S.IMAGE]}
        g = item_generator(self.spec.seed if seed is None else seed, self.epoch if epoch is None else epoch, index)
        flip = bool(torch.rand((), generator=g) < 0.5)
        jitter = sample_jitter(g)
        out = flip_item(item, self.spec.size_wh[0]) if flip else dict(item)
        out[S.IMAGE_AUG] = color_jitter(out[S.IMAGE], jitter)
        return out

    def __getitem__(self, index: int) -> dict[str, Tensor | str]:
        return self.augment_item(self.base_item(index), index)
