"""Predictions made elsewhere (another method, or ``r4dyn predict``), read from a folder for ``r4dyn eval --pred-dir``.

One file per evaluated CAM_FRONT key frame, named by the camera image's file stem (``n008-..._CAM_FRONT__<t>``) or
by the sample token, in one of three kinds (``--pred-kind``):

- ``depth``: ``.npy`` / ``.npz`` float depth in metres, ``(H, W)`` (``r4dyn predict`` writes ``<stem>_depth.npy``);
- ``disp``: ``.npy`` / ``.npz`` disparity ``1 / depth`` (Monodepth2's ``--save_pred_disps`` values and
  ``test_simple``'s ``_disp.npy``; ``r4dyn predict --save-disp npz`` writes ``<stem>_disp.npz``); non-metric
  disparities need median scaling (``--median-scaling auto`` turns it on for this kind);
- ``png``: uint16 PNG, depth in metres x 256 (the KITTI convention; ``r4dyn predict`` writes ``<stem>_depth.png``).

A map of any size is brought to the native camera resolution the way the network's output is
(:func:`r4dyn.eval.run.upsample_depth`); a ``.npz`` holds one array (or several, one of them named ``disp`` or
``depth``), a leading axis of length 1 is dropped. A frame without a file, or a file that is not such a map, is a
:class:`simradar.errors.UserError` naming the file.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from simradar.errors import UserError

__all__ = ["PRED_KINDS", "candidates", "pred_dir_predictor", "read_prediction"]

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
    if arr.ndim != 2 or min(arr.shape) < 2:
        raise UserError(f"bad prediction {path}: expected an (H, W) map, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise UserError(f"bad prediction {path}: non-finite values")
    if kind == "disp":
        if (arr <= 0).any():
            raise UserError(f"bad prediction {path}: disparities must be > 0")
        return 1.0 / arr
    if (arr <= 0).any():
        raise UserError(f"bad prediction {path}: depths must be > 0 (0 is no prediction; give every pixel)")
    return arr


def pred_dir_predictor(folder: str | Path, kind: str, nusc) -> Callable[[dict], np.ndarray]:
    """``item -> (H, W) depth`` for :func:`r4dyn.eval.run.evaluate`: the prediction file of the item's sample."""
    from r4dyn.data import sample as S

    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"prediction folder not found: {folder}")
    if kind not in PRED_KINDS:
        raise UserError(f"--pred-kind must be one of {', '.join(PRED_KINDS)}, got {kind!r}")

    def predict(item: dict) -> np.ndarray:
        cam = nusc.get("sample_data", item[S.SAMPLE_TOKEN])  # the item's key is the CAM_FRONT sample_data token
        token = cam["sample_token"]
        names = candidates(folder, Path(cam["filename"]).stem, token, kind)
        for p in names:
            if p.is_file():
                return read_prediction(p, kind)
        raise UserError(f"no {kind} prediction in {folder} for sample {token} (looked for {names[0].name}, "
                        f"{names[len(names) // 2].name} and the other suffixes {', '.join(_SUFFIXES[kind])})")

    return predict


def evaluate_predictions(folder: str | Path, kind: str, dataroot: str | Path, version: str, split: str = "val",
                         max_samples: int | None = None, median_scaling: bool | None = None, nusc=None,
                         name: str | None = None, progress: bool = False):
    """The :class:`r4dyn.eval.results.Results` of a prediction folder on a nuScenes split: the same frames,
    ground truth and metrics as :func:`r4dyn.eval.run.evaluate` of a checkpoint. ``median_scaling=None`` (auto):
    on for ``disp`` (disparities of a self-supervised method carry no scale), off for ``depth`` and ``png``."""
    from r4dyn.eval.run import evaluate, open_nuscenes
    from r4dyn.train.config import TrainConfig

    if nusc is None:
        nusc = open_nuscenes(dataroot, version)
    predict = pred_dir_predictor(folder, kind, nusc)
    if median_scaling is None:
        median_scaling = kind == "disp"
    # The items' images are not used; the smallest network size keeps reading them cheap.
    cfg = TrainConfig(size_wh=(64, 64), radar_input=False)
    res = evaluate(folder, dataroot, version, split=split, max_samples=max_samples, predict_fn=predict,
                   median_scaling=median_scaling, nusc=nusc, name=name or Path(folder).name, model=(None, cfg),
                   progress=progress)
    res.info.update(preset=None, predictions=str(folder), pred_kind=kind, size_wh=None)
    return res
