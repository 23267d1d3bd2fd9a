"""How much photometric signal does a frame pair carry? The true-warp error per image band.

Self-supervised depth learns only where warping a neighbour frame with the *true* depth and pose explains the
target better than not warping at all. On a world with dense ground-truth depth (``simradar synth`` writes
``gt/CAM_FRONT/depth/<stem>.png``, uint16 metres x 256, 0 = sky) this module warps the previous and next camera
frame into the target with the GT depth and the ego-pose relative transform, and reports per horizontal band
of the image the mean photometric error (:func:`r4dyn.losses.photometric_error`, 0.85 SSIM + 0.15 L1) of

* ``warped``: the source warped with the true depth and pose (the minimum over the two sources, as in the loss);
* ``unwarped``: the source not warped at all (the automask's identity error, minimum over the two sources).

Bands (rows of the network image): ``top`` = the upper third (far structure, sky), ``middle`` = the rows
between, ``road`` = the bottom quarter (the near road in front of the car). A band where ``warped`` stays close
to ``unwarped`` gives the depth there almost no gradient: that is what aliasing procedural textures do under
resampling. Pixels of annotated bodies (instance > 0 in ``gt/CAM_FRONT/instance``) are left out, since the ego
pose does not explain their motion, and so are pixels whose warp leaves the source image. Sky (GT 0) is warped
at 10 km.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from r4dyn.data import sample as S
from r4dyn.eval.structure import band_rows
from r4dyn.geometry import warp
from r4dyn.losses.photometric import photometric_error

__all__ = ["BANDS", "BandErrors", "band_rows", "band_warp_errors", "synth_gt_paths", "true_warp_check"]

BANDS = ("top", "middle", "road")
SKY_DEPTH_M = 1.0e4


@dataclass(frozen=True)
class BandErrors:
    """Mean photometric error per band: ``warped`` with the true depth and pose, ``unwarped`` (identity), pixels."""

    warped: dict[str, float]
    unwarped: dict[str, float]
    pixels: dict[str, int]

    def ratio(self, band: str) -> float:
        """``warped / unwarped`` of a band (1.0 = no signal; smaller = more to learn from)."""
        u = self.unwarped[band]
        return self.warped[band] / u if u > 0 else float("nan")


def band_warp_errors(target: torch.Tensor, sources: Sequence[torch.Tensor], depth_m: torch.Tensor,
                     T_source_from_target: Sequence[torch.Tensor], K: torch.Tensor,
                     keep: torch.Tensor | None = None) -> BandErrors:
    """Band errors of one target frame.

    Args:
        target: (3, H, W) image in [0, 1]; ``sources``: list of (3, H, W) neighbour images.
        depth_m: (H, W) true target camera z-depth, metres (sky already set to a large depth).
        T_source_from_target: list (same order as ``sources``) of (4, 4) target camera -> source camera, metres.
        K: (3, 3) intrinsics at (H, W), pixel centres at integer coordinates (:mod:`r4dyn.geometry`).
        keep: optional (H, W) bool, pixels to score (e.g. the static world).
    """
    tgt = target[None].double()
    d = depth_m[None, None].double()
    k = K[None].double()
    warped_err, ident_err, valid_all = [], [], []
    for src, T in zip(sources, T_source_from_target, strict=True):
        s = src[None].double()
        warped, valid = warp(s, d, T[None].double(), k)
        warped_err.append(photometric_error(warped, tgt)[0, 0])
        ident_err.append(photometric_error(s, tgt)[0, 0])
        valid_all.append(valid[0, 0])
    w_min = torch.stack(warped_err).min(0).values
    i_min = torch.stack(ident_err).min(0).values
    mask = torch.stack(valid_all).all(0)
    if keep is not None:
        mask = mask & keep.bool()
    out_w, out_u, out_n = {}, {}, {}
    for band, rows in band_rows(target.shape[-2]).items():
        m = mask[rows]
        n = int(m.sum())
        out_n[band] = n
        out_w[band] = float(w_min[rows][m].mean()) if n else float("nan")
        out_u[band] = float(i_min[rows][m].mean()) if n else float("nan")
    return BandErrors(out_w, out_u, out_n)


def synth_gt_paths(dataroot: str | os.PathLike, image_filename: str) -> tuple[Path, Path]:
    """(depth PNG, instance PNG) of a ``simradar synth`` camera image (``samples|sweeps/CAM_FRONT/<stem>.jpg``)."""
    stem = Path(image_filename).stem
    gt = Path(dataroot) / "gt" / "CAM_FRONT"
    return gt / "depth" / f"{stem}.png", gt / "instance" / f"{stem}.png"


def _read_png16(path: Path, size_wh: tuple[int, int]) -> np.ndarray:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise FileNotFoundError(f"cannot read ground-truth map {path}")
    if (img.shape[1], img.shape[0]) != tuple(size_wh):
        img = cv2.resize(img, tuple(size_wh), interpolation=cv2.INTER_NEAREST)
    return img


def true_warp_check(dataset, indices: Sequence[int]) -> dict[str, dict[str, float]]:
    """Mean band errors over items of a :class:`r4dyn.data.NuScenesDepth` of a ``simradar synth`` world.

    The dataset must be un-augmented (its images and ``K`` are then the network-size geometry). Returns
    ``{"warped": {band: e}, "unwarped": {band: e}, "ratio": {band: warped / unwarped}, "pixels": {band: n}}``,
    each the mean over the items (pixels: the total).
    """

    nusc = dataset.nusc
    per: list[BandErrors] = []
    for i in indices:
        item = dataset[int(i)]
        token = item[S.SAMPLE_TOKEN]
        sd = nusc.get("sample_data", token)
        h, w = item[S.IMAGE].shape[-2:]
        depth_path, inst_path = synth_gt_paths(dataset.dataroot, sd["filename"])
        depth = _read_png16(depth_path, (w, h)).astype(np.float64) / 256.0
        inst = _read_png16(inst_path, (w, h))
        depth = np.where(depth > 0, depth, SKY_DEPTH_M)
        T_world_from_t = dataset.camera_pose(token)
        poses = [torch.from_numpy(np.linalg.inv(dataset.camera_pose(sd[key])) @ T_world_from_t)
                 for key in ("prev", "next")]
        per.append(band_warp_errors(item[S.IMAGE], [item[S.IMAGE_PREV], item[S.IMAGE_NEXT]],
                                    torch.from_numpy(depth), poses, item[S.K], torch.from_numpy(inst == 0)))
    if not per:
        raise ValueError("no items to check")
    out: dict[str, dict[str, float]] = {"warped": {}, "unwarped": {}, "ratio": {}, "pixels": {}}
    for band in BANDS:
        out["warped"][band] = float(np.nanmean([p.warped[band] for p in per]))
        out["unwarped"][band] = float(np.nanmean([p.unwarped[band] for p in per]))
        out["ratio"][band] = out["warped"][band] / out["unwarped"][band]
        out["pixels"][band] = int(sum(p.pixels[band] for p in per))
    return out
