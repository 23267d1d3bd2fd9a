"""Depth inference: ``r4dyn predict CHECKPOINT IMAGE|FOLDER [...] [--radar PCD ...] [--calib JSON] --out DIR``.

The checkpoint's config gives the network (``DepthNet``, or ``RadarDepthNet`` for radar-input presets), the
network size ``size_wh`` and the depth range. The image is read as RGB, resized to ``size_wh`` with
``cv2.INTER_AREA`` (no crop) and scaled to [0, 1], exactly as :func:`r4dyn.data.transforms.load_image` does.

Radar input (``radar_input`` presets only): ``--radar`` takes one or more nuScenes radar PCD files, the first the
current sweep (the presets train with 4: t-3 .. t0). ``--radar-poses`` is a JSON list with one object per file, in
the same order, ``{"T_world_from_radar": 4x4, "timestamp_us": int}``: the radar sensor's pose in any fixed world
frame when it took that sweep (nuScenes: ``ego_pose`` times the radar's ``calibrated_sensor``) and its time. With
it, every sweep is mapped into the current sweep's frame at the current time exactly as in training
(:func:`r4dyn.radar.accumulate.accumulate_sweeps`: the pose change plus the Doppler shift ``v_comp * (t0 - t)``, or
the pose change only for a checkpoint trained with ``radar_input_doppler: false``). Without it, several sweeps are
taken to be in the current sweep's frame at the current time (give already aligned sweeps; a warning says so).
The checkpoint's ``radar_input_minpool`` applies as in training. ``--calib`` is a JSON object
``{"K": 3x3 intrinsics at the ORIGINAL image size, "T_cam_from_radar": 4x4}``; K is scaled to the network size as
the training data does (``resize_intrinsics`` with the half-pixel convention; pixel centres at integers, as
everywhere), and the radar image is built with :func:`r4dyn.radar.image.radar_input_depth` (min-pooling filter,
nearest point per pixel). Without ``--radar`` an all-zero radar image is fed and a one-line warning printed.
``--radar`` for an image-only checkpoint is ignored with a warning.

Several images (files, or folders of ``.jpg`` / ``.png``) are predicted one by one with the model loaded once;
radar input is for a single image.

Outputs per image (written atomically), at the image's own resolution (the network's depth upsampled as evaluation
does: the disparity resized bilinearly) or with ``resolution="network"`` at ``size_wh``: ``DIR/<stem>_depth.png``
uint16 depth in metres x 256 (KITTI convention, 0 never occurs since depth >= min_depth), ``DIR/<stem>_depth.npy``
float32 metres (H, W), ``DIR/<stem>_preview.png`` colour-mapped inverse depth (``cv2.COLORMAP_MAGMA``, near =
bright) with its colour key in metres underneath, and with ``save_disp`` the disparity ``1 / depth``
(``<stem>_disp.npz``, array ``disp``, or ``.npy``), which ``r4dyn eval --pred-dir DIR --pred-kind disp`` reads back.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from r4dyn.colormap import preview_image
from r4dyn.data import NuScenesDepth
from r4dyn.data import sample as S
from r4dyn.data.spec import eval_spec
from r4dyn.data.transforms import load_image, resize_intrinsics
from r4dyn.eval.upsample import upsample_depth
from r4dyn.models import DepthNet
from r4dyn.models.depth_decoder import disp_to_depth
from r4dyn.models.loading import load_state
from r4dyn.radar.image import radar_input_depth
from r4dyn.train import TrainConfig, load_checkpoint
from simradar.errors import UserError
from simradar.geometry import invert_transform, is_rigid_transform
from simradar.io.atomic import atomic_save_npy, atomic_write_bytes
from simradar.io.nuscenes import open_nuscenes
from simradar.io.owned import check_own_file, refuse_input_overlap, with_png_fingerprint, written_by
from simradar.io.pcd import read_radar_pcd
from simradar.io.png import encode_image

__all__ = ["PredictResult", "image_files", "load_calib", "load_depth_model", "load_radar_poses", "predict",
           "predict_many", "radar_image_from_pcds", "sweep_alignment"]




@dataclass(frozen=True)
class PredictResult:
    depth: np.ndarray  # (H, W) float32 metres at the output resolution (the image's own, or the network's)
    radar_points: int  # non-zero pixels of the radar input image (0 for image-only models)
    paths: dict[str, Path]


def load_depth_model(checkpoint: str | Path) -> tuple[Any, Any]:
    """(depth network in eval mode, TrainConfig) from a checkpoint file or run directory."""

    try:
        ckpt = load_checkpoint(checkpoint)
    except (FileNotFoundError, OSError, RuntimeError, EOFError, ValueError) as exc:
        raise UserError(f"cannot read checkpoint {checkpoint}: {exc}") from None
    if not isinstance(ckpt, dict) or "config" not in ckpt or "depth_net" not in ckpt:
        raise UserError(f"not an r4dyn training checkpoint: {checkpoint}")
    try:
        cfg = TrainConfig.from_dict(ckpt["config"])
    except (ValueError, TypeError) as exc:
        raise UserError(f"bad config in checkpoint {checkpoint}: {exc}") from None
    net = DepthNet(radar_input=cfg.data.radar_input)
    try:
        load_state(net, ckpt["depth_net"], f"checkpoint {checkpoint} (preset {cfg.preset})")
    except (ValueError, RuntimeError) as exc:
        raise UserError(str(exc).splitlines()[0]) from None
    net.eval()
    return net, cfg


def run_depth_net(net, cfg, image, radar_image=None):
    """Depth ``(B, 1, H, W)`` metres (torch, no grad) of ``image`` ``(B, 3, H, W)`` in [0, 1].

    Radar-input presets (``cfg.data.radar_input``) also take ``radar_image`` ``(B, 1, H, W)`` metres (0 = no point);
    disparity becomes depth with the config's ``min_depth`` / ``max_depth`` (``disp_to_depth``), scale 0.
    """
    import torch


    with torch.no_grad():
        out = net(image, radar_image)
        _, depth = disp_to_depth(out[("disp", 0)], cfg.model.min_depth, cfg.model.max_depth)
    return depth


def _matrix(value: Any, shape: tuple[int, int], name: str, path: Path, what: str = "calib") -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise UserError(f"bad {what} {path}: {name} is not a numeric matrix") from None
    if arr.shape != shape or not np.isfinite(arr).all():
        raise UserError(f"bad {what} {path}: {name} must be a finite {shape[0]}x{shape[1]} matrix")
    return arr


def _read_json(p: Path, what: str) -> Any:
    """The JSON document of ``p``; one-line UserErrors ``<what> file not found: p`` / ``bad <what> p: why``."""
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise UserError(f"{what} file not found: {p}") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"bad {what} {p}: {exc}") from None


def load_calib(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(K (3,3) at the original image size, T_cam_from_radar (4,4)) from a calibration JSON file."""
    p = Path(path)
    data = _read_json(p, "calib")
    if not isinstance(data, dict) or "K" not in data or "T_cam_from_radar" not in data:
        raise UserError(f"bad calib {p}: expected a JSON object with K and T_cam_from_radar")
    K = _matrix(data["K"], (3, 3), "K", p)
    T = _matrix(data["T_cam_from_radar"], (4, 4), "T_cam_from_radar", p)
    if K[0, 0] <= 0 or K[1, 1] <= 0 or not np.allclose(K[2], (0, 0, 1)):
        raise UserError(f"bad calib {p}: K needs positive focal lengths and last row 0 0 1")
    if not is_rigid_transform(T):
        raise UserError(f"bad calib {p}: T_cam_from_radar must be a rigid transform (last row 0 0 0 1)")
    return K, T


def read_image(path: str | Path, size_wh: tuple[int, int], reduced: bool = False) -> tuple[Any, tuple[int, int]]:
    """((3, H, W) float32 tensor in [0, 1], original (W, H)), decoded as the checkpoint's training images were
    (``reduced``: ``data.reduced_decode``); UserError when missing or unreadable."""

    return load_image(str(path), size_wh, reduced=reduced)


def load_radar_poses(path: str | Path, n_sweeps: int) -> list[tuple[np.ndarray, int]]:
    """[(T_world_from_radar (4,4), timestamp_us)] of ``n_sweeps`` sweeps from a ``--radar-poses`` JSON file (a list
    of ``{"T_world_from_radar": 4x4, "timestamp_us": int}``, the current sweep first)."""
    p = Path(path)
    data = _read_json(p, "radar poses")
    if not isinstance(data, list) or not all(isinstance(d, dict) for d in data):
        raise UserError(f"bad radar poses {p}: expected a JSON list of objects with T_world_from_radar and "
                        "timestamp_us")
    if len(data) != n_sweeps:
        raise UserError(f"bad radar poses {p}: {len(data)} poses for {n_sweeps} --radar files (one each, same order)")
    out = []
    for i, d in enumerate(data):
        if "T_world_from_radar" not in d or "timestamp_us" not in d:
            raise UserError(f"bad radar poses {p}: entry {i} needs T_world_from_radar and timestamp_us")
        T = _matrix(d["T_world_from_radar"], (4, 4), f"entry {i} T_world_from_radar", p, "radar poses")
        if not is_rigid_transform(T):
            raise UserError(f"bad radar poses {p}: entry {i} T_world_from_radar must be a rigid transform")
        t = d["timestamp_us"]
        if isinstance(t, bool) or not isinstance(t, int):
            raise UserError(f"bad radar poses {p}: entry {i} timestamp_us must be an integer (microseconds)")
        out.append((T, t))
    return out


def sweep_alignment(poses: list[tuple[np.ndarray, int]]) -> list[tuple[np.ndarray, float]]:
    """[(T_ref_from_sweep (4,4), dt_s = t_ref - t_sweep)] per sweep, the reference being the first (current) sweep:
    ``T_ref_from_sweep = inv(T_world_from_radar_ref) @ T_world_from_radar_sweep``."""

    T_ref, t_ref = poses[0]
    T_ref_from_world = invert_transform(T_ref)  # rigid (checked on load), as the dataset's own alignment
    return [(T_ref_from_world @ T, (t_ref - t) * 1e-6) for T, t in poses]


def radar_image_from_pcds(pcds: list[str | Path], K_orig: np.ndarray, T_cam_from_radar: np.ndarray,
                          orig_wh: tuple[int, int], size_wh: tuple[int, int],
                          poses: list[tuple[np.ndarray, int]] | None = None, minpool: bool = True,
                          doppler: bool = True) -> np.ndarray:
    """(H, W) float32 sparse radar depth (metres, 0 = empty) at the network size from radar PCD files, the first the
    current sweep; ``poses`` (:func:`load_radar_poses`) align the others to it (else they are taken as aligned).
    ``T_cam_from_radar``: the camera from the current sweep's radar frame; ``minpool`` / ``doppler``: the
    checkpoint's ``radar_input_minpool`` / ``radar_input_doppler``."""
    import torch


    align = sweep_alignment(poses) if poses is not None else [(np.eye(4), 0.0)] * len(pcds)
    sweeps = []
    for pcd, (T_ref_from_sweep, dt_s) in zip(pcds, align, strict=True):
        try:
            records = read_radar_pcd(pcd)
        except UserError as exc:
            raise UserError(f"cannot read radar PCD: {exc}") from None
        sweeps.append((records, T_ref_from_sweep, dt_s))
    K = resize_intrinsics(torch.as_tensor(K_orig, dtype=torch.float64), orig_wh, size_wh).numpy()
    return radar_input_depth(sweeps, T_cam_from_radar, K, size_wh, minpool=minpool, doppler=doppler)


RESOLUTIONS = ("input", "network")
DISP_FORMATS = ("npz", "npy")
IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png")


def image_files(inputs: list[str | Path]) -> list[Path]:
    """The image files of ``inputs``: files as given, folders expanded to their ``.jpg`` / ``.jpeg`` / ``.png``
    files (sorted, not recursive). UserError for a missing path, an empty folder or two inputs with one stem (their
    outputs would collide)."""
    files: list[Path] = []
    for raw in inputs:
        p = Path(raw)
        if p.is_dir():
            found = sorted(q for q in p.iterdir() if q.suffix.lower() in IMAGE_SUFFIXES and q.is_file())
            if not found:
                raise UserError(f"no .jpg / .jpeg / .png images in folder {p}")
            files += found
        elif p.is_file():
            files.append(p)
        else:
            raise UserError(f"image not found: {p}")
    stems: dict[str, Path] = {}
    for f in files:
        if f.stem in stems and stems[f.stem] != f:
            raise UserError(f"two inputs named {f.stem}: {stems[f.stem]} and {f} (their outputs would collide)")
        stems[f.stem] = f
    return files


def _check_output_options(resolution: str, save_disp: str | None) -> None:
    if resolution not in RESOLUTIONS:
        raise UserError(f"--resolution must be one of {', '.join(RESOLUTIONS)}, got {resolution!r}")
    if save_disp is not None and save_disp not in DISP_FORMATS:
        raise UserError(f"--save-disp must be one of {', '.join(DISP_FORMATS)}, got {save_disp!r}")


def _finish(depth: np.ndarray, orig_wh: tuple[int, int], resolution: str, stem: str, out_dir: Path,
            save_disp: str | None, n_radar: int) -> PredictResult:
    """The network-size depth brought to the output resolution (``input``: the image's, upsampled as evaluation
    does) and written (:func:`_write_outputs`)."""
    if resolution == "input":
        depth = upsample_depth(depth, orig_wh).astype(np.float32)
    return PredictResult(depth=depth, radar_points=n_radar, paths=_write_outputs(depth, stem, out_dir, save_disp))


#: The fingerprint of predict's PNGs (a ``tEXt`` chunk): the files of a stem are predict's when its depth PNG is.
TOOL = "r4dyn predict"


def output_paths(stem: str, out_dir: str | Path, save_disp: str | None = None) -> dict[str, Path]:
    """The files predict writes for an image ``stem`` into ``out_dir``."""
    out_dir = Path(out_dir)
    paths = {"png": out_dir / f"{stem}_depth.png", "npy": out_dir / f"{stem}_depth.npy",
             "preview": out_dir / f"{stem}_preview.png"}
    if save_disp is not None:
        paths["disp"] = out_dir / f"{stem}_disp.{save_disp}"
    return paths


def check_outputs(stems: list[str], out_dir: str | Path, save_disp: str | None = None) -> None:
    """UserError (one line) unless every output of ``stems`` is new or an earlier predict output: a PNG must carry
    predict's fingerprint, and the .npy / .npz of a stem are predict's only when its depth PNG is (no
    user file is written over)."""
    for stem in stems:
        paths = output_paths(stem, out_dir, save_disp)
        ours = written_by(paths["png"]) == TOOL
        for key, path in paths.items():
            if key in ("png", "preview"):
                check_own_file(path, "--out", TOOL)
            elif path.exists() and not ours:
                raise UserError(f"--out {path} exists and was not written by {TOOL}: it is not overwritten "
                                f"(choose another --out, or remove it)")


def _write_outputs(depth: np.ndarray, stem: str, out_dir: Path, save_disp: str | None) -> dict[str, Path]:
    """``<stem>_depth.png`` (uint16, metres x 256), ``_depth.npy``, ``_preview.png`` and with ``save_disp`` the
    disparity, each written atomically, never over a file predict did not write (:func:`check_outputs`); returns
    their paths."""
    check_outputs([stem], out_dir, save_disp)
    paths = output_paths(stem, out_dir, save_disp)
    png16 = np.clip(np.round(depth.astype(np.float64) * 256.0), 1, 65535).astype(np.uint16)
    atomic_write_bytes(paths["png"], with_png_fingerprint(encode_image(png16), TOOL))
    atomic_save_npy(paths["npy"], depth)
    atomic_write_bytes(paths["preview"], with_png_fingerprint(encode_image(preview_image(depth)), TOOL))
    if save_disp is not None:
        disp = (1.0 / depth.astype(np.float64)).astype(np.float32)
        if save_disp == "npy":
            atomic_save_npy(paths["disp"], disp)
        else:
            import io

            buf = io.BytesIO()
            np.savez_compressed(buf, disp=disp)
            atomic_write_bytes(paths["disp"], buf.getvalue())
    return paths


def predict(checkpoint: str | Path, image: str | Path, out_dir: str | Path, radar: list[str | Path] | None = None,
            calib: str | Path | None = None, warn=print, resolution: str = "input", save_disp: str | None = None,
            model=None, radar_poses: str | Path | None = None) -> PredictResult:
    """Run the checkpoint's depth network on one image and write its outputs (see the module docstring).

    ``resolution``: ``input`` (default) writes the depth at the image's own size, upsampled from the network size
    as evaluation does (:func:`r4dyn.eval.run.upsample_depth`); ``network`` at ``size_wh``. ``save_disp``: ``npz``
    or ``npy`` also writes the disparity ``1 / depth`` at that size (``<stem>_disp.npz`` with the array ``disp``,
    or ``<stem>_disp.npy``), as Monodepth2 saves its predictions. ``model``: an already loaded
    ``(net, TrainConfig)``. ``radar_poses``: the ``--radar-poses`` JSON file (module docstring)."""
    import torch

    _check_output_options(resolution, save_disp)
    radar = list(radar or [])
    for pcd in radar:
        if not Path(pcd).is_file():
            raise UserError(f"radar PCD not found: {pcd}")
    K_T = load_calib(calib) if calib is not None else None
    if radar_poses is not None and not radar:
        raise UserError("--radar-poses goes with --radar (one pose per radar file)")
    poses = load_radar_poses(radar_poses, len(radar)) if radar_poses is not None else None
    net, cfg = model if model is not None else load_depth_model(checkpoint)
    img, orig_wh = read_image(image, cfg.data.size_wh, reduced=cfg.data.reduced_decode)
    w, h = cfg.data.size_wh
    n_radar = 0
    if cfg.data.radar_input:
        if radar:
            if K_T is None:
                raise UserError("--radar needs --calib JSON with K and T_cam_from_radar")
            cx, cy = K_T[0][0, 2], K_T[0][1, 2]
            if not (0.0 <= cx < orig_wh[0] and 0.0 <= cy < orig_wh[1]):
                raise UserError(f"bad calib {calib}: its principal point ({cx:g}, {cy:g}) lies outside the "
                                f"{orig_wh[0]}x{orig_wh[1]} image {image}; K must be at the image's own size")
            if len(radar) > 1 and poses is None:
                warn(f"r4dyn: warning: {len(radar)} radar sweeps without --radar-poses are taken as already aligned "
                     "to the current sweep (no ego-motion or Doppler compensation)")
            rimg = radar_image_from_pcds(radar, K_T[0], K_T[1], orig_wh, cfg.data.size_wh, poses,
                                         minpool=cfg.data.input_minpool, doppler=cfg.data.input_doppler)
        else:
            warn(f"r4dyn: warning: preset {cfg.preset} takes radar input but no --radar given; "
                 "feeding an all-zero radar image")
            rimg = np.zeros((h, w), dtype=np.float32)
        n_radar = int(np.count_nonzero(rimg))
    elif radar:
        warn(f"r4dyn: warning: preset {cfg.preset} takes no radar input; --radar ignored")
    radar_t = torch.from_numpy(rimg)[None, None] if cfg.data.radar_input else None
    depth = run_depth_net(net, cfg, img.unsqueeze(0), radar_t)[0, 0].numpy().astype(np.float32)
    return _finish(depth, orig_wh, resolution, Path(image).stem, Path(out_dir), save_disp, n_radar)


def predict_many(checkpoint: str | Path, inputs: list[str | Path], out_dir: str | Path, warn=print,
                 resolution: str = "input", save_disp: str | None = None, progress=None) -> list[PredictResult]:
    """:func:`predict` for image files and folders (:func:`image_files`), the model loaded once, no radar.
    ``progress(done, total, path)`` is called after each image."""
    files = image_files(inputs)
    refuse_input_overlap(out_dir, inputs, "--out", may_hold_inputs=True)  # a rerun must not read its own outputs
    stems = [f.stem for f in files]
    twice = sorted({s for s in stems if stems.count(s) > 1})
    if twice:
        raise UserError(f"images {', '.join(twice[:3])} appear more than once by name (different folders or "
                        f"extensions): their outputs in --out would overwrite each other; predict them apart")
    check_outputs(stems, out_dir, save_disp)  # every image's outputs checked before the first is written
    model = load_depth_model(checkpoint)
    results = []
    for i, f in enumerate(files):
        results.append(predict(checkpoint, f, out_dir, warn=warn, resolution=resolution, save_disp=save_disp,
                               model=model))
        if progress is not None:
            progress(i + 1, len(files), f)
    return results


def predict_sample(checkpoint: str | Path, dataroot: str | Path, version: str, token: str, out_dir: str | Path,
                   resolution: str = "input", save_disp: str | None = None,
                   radar_channel: str | None = None) -> PredictResult:
    """Predict one nuScenes CAM_FRONT key frame (``token``: its sample token or the CAM_FRONT sample_data token)
    from the dataset itself: the item is built as evaluation builds it (:func:`r4dyn.data.spec.eval_spec`), so a
    radar-input model gets its multi-sweep input accumulated with the sweeps' poses, timestamps and Doppler exactly
    as in training. ``radar_channel``: the input channel (None: the checkpoint's). Outputs as :func:`predict`,
    named by the image's file stem."""
    import torch


    _check_output_options(resolution, save_disp)
    net, cfg = load_depth_model(checkpoint)
    nusc = open_nuscenes(dataroot, version)
    def record(table: str, tok: str):
        try:
            return nusc.get(table, tok)
        except KeyError:
            return None

    sample = record("sample", token)
    cam = sample["data"].get("CAM_FRONT", "") if sample is not None else token
    if record("sample_data", cam) is None:
        raise UserError(f"{token} is neither a sample nor a sample_data token of {version} in {dataroot}")
    ds = NuScenesDepth(dataroot, version, split="all", spec=eval_spec(cfg, radar_channel), nusc=nusc)
    index = {tok: i for i, (tok, _) in enumerate(ds.items)}
    if cam not in index:
        raise UserError(f"{token}: not a CAM_FRONT key frame with a previous and a next frame in {version}")
    item = ds[index[cam]]
    radar = item.get(S.RADAR_IMAGE)
    with torch.no_grad():
        depth = run_depth_net(net, cfg, item[S.IMAGE].unsqueeze(0),
                              None if radar is None else radar.unsqueeze(0))[0, 0].numpy().astype(np.float32)
    sd = nusc.get("sample_data", cam)
    n_radar = 0 if radar is None else int(np.count_nonzero(radar.numpy()))
    return _finish(depth, (int(sd["width"]), int(sd["height"])), resolution, Path(sd["filename"]).stem,
                   Path(out_dir), save_disp, n_radar)

