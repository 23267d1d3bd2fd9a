"""Training items computed once and kept in memory, augmented on the fly.

A dataset whose items split into a deterministic :meth:`base_item` (images at network size, intrinsics, odometry,
radar maps) and :meth:`augment_item` (flip and colour jitter drawn from ``(seed, epoch, index)``), such as
:class:`r4dyn.data.NuScenesDepth`, gives exactly the same training items through :class:`CachedItems`, but reads,
resizes and prepares radar for each index only once: several models, seeds and epochs then share that work (the
synthetic study trains 13 runs on one cache; a GPU run is no longer bound by JPEG decoding). Build the base dataset
with every key its users need (e.g. radar supervision and input): :func:`r4dyn.train.loop.check_dataset` accepts a
dataset with more keys than a run uses.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

from torch.utils.data import Dataset

from r4dyn.data.base import DepthDataset

__all__ = ["CachedItems"]


class CachedItems(Dataset):
    """A view of ``dataset`` on ``indices`` (default: all) with base items cached in ``store`` and its own
    augmentation ``seed`` (default: the dataset's).

    ``set_epoch`` selects the augmentation draw; :meth:`with_seed` gives a view sharing the same cache.
    """

    def __init__(self, dataset: Any, indices: Sequence[int] | None = None, seed: int | None = None,
                 store: dict[int, dict] | None = None) -> None:

        if not isinstance(dataset, DepthDataset):
            raise TypeError(f"{type(dataset).__name__} is not a DepthDataset (no base_item / augment_item to cache)")
        self.dataset = dataset
        self.indices = list(range(len(dataset))) if indices is None else [int(i) for i in indices]
        self.seed = int(dataset.spec.seed if seed is None else seed)
        self.epoch = 0
        self.store: dict[int, dict] = {} if store is None else store

    @property
    def spec(self):
        """The base dataset's :class:`r4dyn.data.spec.DataSpec`, with this view's augmentation seed."""
        return self.dataset.spec.replace(seed=self.seed)

    def with_seed(self, seed: int) -> CachedItems:
        return CachedItems(self.dataset, self.indices, seed, self.store)

    def __len__(self) -> int:
        return len(self.indices)

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def base(self, i: int) -> dict:
        j = self.indices[i]
        if j not in self.store:
            self.store[j] = self.dataset.base_item(j)
        return self.store[j]

    def fill(self, progress: Callable[[int, int], None] | None = None) -> None:
        """Compute every base item now (``progress(done, total)`` after each)."""
        for i in range(len(self)):
            self.base(i)
            if progress is not None:
                progress(i + 1, len(self))

    def __getitem__(self, i: int) -> dict:
        return self.dataset.augment_item(self.base(i), self.indices[i], seed=self.seed, epoch=self.epoch)

    def summary(self) -> str:
        return f"{self.dataset.summary()}; {len(self)} of them used, cached in memory"
