"""Predictions made elsewhere (another method, or ``r4dyn predict``), read from a folder for ``r4dyn eval --pred-dir``.

One file per evaluated CAM_FRONT key frame, named by the camera image's file stem (``n008-..._CAM_FRONT__<t>``) or
by the sample token, in one of three kinds (``--pred-kind``):

- ``depth``: ``.npy`` / ``.npz`` float depth in metres, ``(H, W)`` (``r4dyn predict`` writes ``<stem>_depth.npy``);
- ``disp``: ``.npy`` / ``.npz`` disparity ``1 / depth`` (Monodepth2's ``--save_pred_disps`` values and
  ``test_simple``'s ``_disp.npy``; ``r4dyn predict --save-disp npz`` writes ``<stem>_disp.npz``); non-metric
  disparities need median scaling (``--median-scaling auto`` turns it on for this kind);
- ``png``: uint16 PNG, depth in metres x 256 (the KITTI convention; ``r4dyn predict`` writes ``<stem>_depth.png``).

Or one stacked file (``--pred-dir FILE.npy|.npz`` with ``--pred-order LIST``): an ``(N, H, W)`` array, as
Monodepth2's ``--save_pred_disps`` writes, whose ``i``-th map belongs to line ``i`` of LIST (a CAM_FRONT image
stem, an image path or a sample token per line).

A map of any size is brought to the native camera resolution the way the network's output is
(:func:`r4dyn.eval.run.upsample_depth`); a ``.npz`` holds one array (or several, one of them named ``disp`` or
``depth``), a leading axis of length 1 is dropped. A frame without a file, or a file that is not such a map, is a
:class:`simradar.errors.UserError` naming the file.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from r4dyn.data import sample as S
from r4dyn.eval.run import evaluate, open_nuscenes
from r4dyn.train.config import TrainConfig
from simradar.errors import UserError, read_input_bytes

__all__ = ["PRED_KINDS", "candidates", "check_map", "pred_dir_predictor", "read_prediction", "stacked_predictor"]

PRED_KINDS = ("depth", "disp", "png")
_SUFFIXES = {"depth": ("_depth.npy", "_depth.npz", ".npy", ".npz"), "disp": ("_disp.npz", "_disp.npy", ".npz", ".npy"),
             "png": ("_depth.png", ".png")}


def candidates(folder: Path, stem: str, token: str, kind: str) -> list[Path]:
    """The file names a frame's prediction may have, in the order they are tried."""
    return [folder / f"{name}{suffix}" for name in (stem, token) for suffix in _SUFFIXES[kind]]


def _array(path: Path, kind: str) -> np.ndarray:
    try:
        if path.suffix == ".png":
            import cv2

            raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
            if raw is None or raw.dtype != np.uint16 or raw.ndim != 2:
                raise UserError(f"bad prediction {path}: expected a 16-bit single-channel PNG (metres x 256)")
            return raw.astype(np.float64) / 256.0
        data = np.load(path, allow_pickle=False)
        if isinstance(data, np.lib.npyio.NpzFile):
            with data:
                keys = list(data.keys())
                key = next((k for k in (kind, "disp", "depth") if k in keys), keys[0] if len(keys) == 1 else None)
                if key is None:
                    raise UserError(f"bad prediction {path}: {len(keys)} arrays and none named disp or depth")
                data = data[key]
        return np.asarray(data, dtype=np.float64)
    except UserError:
        raise
    except (OSError, ValueError, EOFError) as exc:
        raise UserError(f"cannot read prediction {path}: {exc}") from None


def read_prediction(path: str | Path, kind: str) -> np.ndarray:
    """(H, W) float64 depth in metres of one prediction file of ``kind`` (see the module docstring)."""
    if kind not in PRED_KINDS:
        raise ValueError(f"kind must be one of {PRED_KINDS}, got {kind!r}")
    path = Path(path)
    arr = _array(path, kind)
    while arr.ndim > 2 and arr.shape[0] == 1:
        arr = arr[0]
    return check_map(arr, kind, str(path))


def check_map(arr: np.ndarray, kind: str, where: str) -> np.ndarray:
    """One (H, W) prediction of ``kind`` as depth in metres; ``where`` names it in the error."""
    if arr.ndim != 2 or min(arr.shape) < 2:
        raise UserError(f"bad prediction {where}: expected an (H, W) map, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise UserError(f"bad prediction {where}: non-finite values")
    if kind == "disp":
        if (arr <= 0).any():
            raise UserError(f"bad prediction {where}: disparities must be > 0")
        return 1.0 / arr
    if (arr <= 0).any():
        raise UserError(f"bad prediction {where}: depths must be > 0 (0 is no prediction; give every pixel)")
    return arr


#: Largest relative difference between a prediction's aspect ratio and its image's: a network input is the image
#: resized, so the ratios agree up to rounding to the network's size multiples (Monodepth2's KITTI 640x192 for
#: 1242x375: 0.7 %, nuScenes 576x320 for 1600x900: 1.2 %); a map of another shape belongs to other images.
ASPECT_TOLERANCE = 0.05


def check_aspect(depth: np.ndarray, cam: dict, where: str) -> np.ndarray:
    """``depth`` when its (H, W) has the aspect ratio of the camera image ``cam`` (sample_data record) within
    :data:`ASPECT_TOLERANCE`, else a UserError naming ``where``."""
    h, w = depth.shape
    want = cam["width"] / cam["height"]
    if abs((w / h) / want - 1.0) > ASPECT_TOLERANCE:
        raise UserError(f"bad prediction {where}: a {w}x{h} map for a {cam['width']}x{cam['height']} image (aspect "
                        f"{w / h:.3f} vs {want:.3f}; a prediction is the whole image at any size)")
    return depth


def stacked_predictor(path: str | Path, order: str | Path, kind: str, nusc) -> Callable[[dict], np.ndarray]:
    """``item -> (H, W) depth`` from one ``(N, H, W)`` array file and its order list (see the module docstring)."""

    path, order = Path(path), Path(order)
    maps = _array(path, kind)
    if maps.ndim == 4 and maps.shape[1] == 1:  # (N, 1, H, W)
        maps = maps[:, 0]
    if maps.ndim != 3:
        raise UserError(f"bad prediction {path}: a stacked file holds an (N, H, W) array, got shape {maps.shape}")
    try:
        names = [ln.strip() for ln in read_input_bytes(order, "prediction order list").decode().splitlines()]
    except UnicodeDecodeError:
        raise UserError(f"{order}: prediction order list is not text") from None
    names = [n for n in names if n]
    if len(names) != len(maps):
        raise UserError(f"{order}: {len(names)} names for the {len(maps)} maps of {path}")
    index: dict[str, int] = {}
    for i, n in enumerate(names):
        key = Path(n).stem if "/" in n or n.endswith((".jpg", ".png")) else n
        if key in index:  # which of the two maps is that frame's? refusing beats a silent guess
            raise UserError(f"{order}: line {i + 1} names {key} again (first on line {index[key] + 1}): each map "
                            f"needs its own image stem or sample token")
        index[key] = i

    def predict(item: dict) -> np.ndarray:
        cam = nusc.get("sample_data", item[S.SAMPLE_TOKEN])
        stem, token = Path(cam["filename"]).stem, cam["sample_token"]
        i = index.get(stem, index.get(token))
        if i is None:
            raise UserError(f"{order}: no line for sample {token} (image {stem})")
        return check_aspect(check_map(maps[i], kind, f"{path}[{i}]"), cam, f"{path}[{i}]")

    return predict


def pred_dir_predictor(folder: str | Path, kind: str, nusc, order: str | Path | None = None
                       ) -> Callable[[dict], np.ndarray]:
    """``item -> (H, W) depth`` for :func:`r4dyn.eval.run.evaluate`: the prediction file of the item's sample, or
    its map in a stacked file (``folder`` a ``.npy`` / ``.npz`` file, ``order`` its list)."""

    folder = Path(folder)
    if kind not in PRED_KINDS:
        raise UserError(f"--pred-kind must be one of {', '.join(PRED_KINDS)}, got {kind!r}")
    if folder.is_file() and folder.suffix in (".npy", ".npz"):
        if order is None:
            raise UserError(f"{folder}: a stacked prediction file needs --pred-order LIST (one image stem or sample "
                            "token per line, in the array's order)")
        return stacked_predictor(folder, order, kind, nusc)
    if order is not None:
        raise UserError("--pred-order goes with a stacked .npy/.npz file, not a folder")
    if not folder.is_dir():
        raise UserError(f"prediction folder not found: {folder}")

    def predict(item: dict) -> np.ndarray:
        cam = nusc.get("sample_data", item[S.SAMPLE_TOKEN])  # the item's key is the CAM_FRONT sample_data token
        token = cam["sample_token"]
        names = candidates(folder, Path(cam["filename"]).stem, token, kind)
        for p in names:
            if p.is_file():
                return check_aspect(read_prediction(p, kind), cam, str(p))
        raise UserError(f"no {kind} prediction in {folder} for sample {token} (looked for {names[0].name}, "
                        f"{names[len(names) // 2].name} and the other suffixes {', '.join(_SUFFIXES[kind])})")

    return predict


def evaluate_predictions(folder: str | Path, kind: str, dataroot: str | Path, version: str, split: str = "val",
                         max_samples: int | None = None, median_scaling: bool | None = None, nusc=None,
                         name: str | None = None, progress: bool = False, order: str | Path | None = None):
    """The :class:`r4dyn.eval.results.Results` of a prediction folder on a nuScenes split: the same frames,
    ground truth and metrics as :func:`r4dyn.eval.run.evaluate` of a checkpoint. ``median_scaling=None`` (auto):
    on for ``disp`` (disparities of a self-supervised method carry no scale), off for ``depth`` and ``png``."""

    if nusc is None:
        nusc = open_nuscenes(dataroot, version)
    predict = pred_dir_predictor(folder, kind, nusc, order=order)
    if median_scaling is None:
        median_scaling = kind == "disp"
    # The items' images are not used; the smallest network size keeps reading them cheap.
    cfg = TrainConfig().replace({"data.size_wh": (64, 64), "data.radar_input": False})
    res = evaluate(folder, dataroot, version, split=split, max_samples=max_samples, predict_fn=predict,
                   median_scaling=median_scaling, nusc=nusc, name=name or Path(folder).stem, model=(None, cfg),
                   progress=progress)
    res.info.update(preset=None, predictions=str(folder), pred_kind=kind, size_wh=None)
    return res
