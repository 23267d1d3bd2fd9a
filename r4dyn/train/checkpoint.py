"""Training checkpoints: models, optimizer, scheduler, counters, RNG states and the config in one file.

Layout under a run directory: ``checkpoints/step_XXXXXXX.ckpt`` (7-digit global step) and ``checkpoints/last.ckpt``
(a copy of the newest). Files are written to a temporary name first and renamed, so a crash never leaves a
truncated checkpoint behind. They hold tensors and plain values only (the RNG states too) and are loaded with
``torch.load(weights_only=True)``, so a crafted file cannot run code on load; a checkpoint of an older r4dyn
(pickled numpy RNG state) is refused with the one command that converts it into a new file,
:func:`upgrade_checkpoint`.
"""

from __future__ import annotations

import os
import pickle
import random
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import torch

from r4dyn.models import DepthNet, PoseNet
from r4dyn.models.monodepth2 import is_monodepth2_folder, load_monodepth2, monodepth2_size_wh
from r4dyn.train.config import load_preset
from simradar.errors import UserError

__all__ = ["EXPORT_FORMAT", "capture_rng_state", "checkpoint_path", "export_weights", "load_checkpoint",
           "monodepth2_checkpoint", "require_training_state", "restore_rng_state", "save_checkpoint"]

CHECKPOINT_DIR = "checkpoints"
LAST = "last.ckpt"
EXPORT_FORMAT = "r4dyn-weights/1"


def checkpoint_path(out_dir: str | Path, step: int) -> Path:
    return Path(out_dir) / CHECKPOINT_DIR / f"step_{step:07d}.ckpt"


def _plain_rng(torch_state: torch.Tensor, numpy_state: tuple, python_state: tuple) -> dict[str, Any]:
    """RNG states as tensors and plain values only (what ``torch.load(weights_only=True)`` reads)."""
    kind, keys, pos, has_gauss, gauss = numpy_state
    version, internal, gauss_next = python_state
    return {"torch": torch_state,
            "numpy": {"kind": str(kind), "keys": torch.from_numpy(np.asarray(keys, np.int64)), "pos": int(pos),
                      "has_gauss": int(has_gauss), "cached_gaussian": float(gauss)},
            "python": {"version": int(version), "state": torch.tensor(internal, dtype=torch.int64),
                       "gauss_next": gauss_next}}


def capture_rng_state() -> dict[str, Any]:
    """The torch, numpy and Python RNG states, as tensors and plain values only, so that a checkpoint loads with
    ``torch.load(weights_only=True)`` (no pickled numpy or Python objects)."""
    # the legacy global numpy RNG is saved on purpose: third-party code may draw from it
    return _plain_rng(torch.get_rng_state(), np.random.get_state(), random.getstate())  # noqa: NPY002


def restore_rng_state(state: dict[str, Any]) -> None:
    torch.set_rng_state(state["torch"])
    n, py = state["numpy"], state["python"]
    np.random.set_state((n["kind"], n["keys"].numpy().astype(np.uint32), n["pos"], n["has_gauss"],  # noqa: NPY002
                         n["cached_gaussian"]))
    random.setstate((py["version"], tuple(int(x) for x in py["state"].tolist()), py["gauss_next"]))


def _save_durable(obj: Any, path: Path) -> None:
    """torch.save to a temporary name, fsync, rename, fsync the folder: a crash leaves the old file or the new one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            torch.save(obj, f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        tmp.unlink(missing_ok=True)
        if isinstance(exc, OSError) and exc.filename in (str(tmp), None):  # name the file, not the temp name
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        if isinstance(exc, RuntimeError) and "write" in str(exc).lower():  # torch's writer on a full disk
            raise UserError(f"cannot write {path}: {str(exc).splitlines()[0].strip()} (is the disk full?)") from None
        raise
    fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def save_checkpoint(out_dir: str | Path, state: dict[str, Any], keep_last: int = 0) -> Path:
    """Write ``state`` (must contain ``step``) as ``step_XXXXXXX.ckpt`` and point ``last.ckpt`` at it; returns the path.

    The step file is written durably (:func:`_save_durable`); ``last.ckpt`` is a relative symbolic link (a copy where
    the file system has none), replaced atomically. ``keep_last > 0`` deletes all but the newest ``keep_last`` step
    files. Stale temporaries of killed saves are removed first."""
    path = checkpoint_path(out_dir, int(state["step"]))
    path.parent.mkdir(parents=True, exist_ok=True)
    for stale in path.parent.glob(".*.tmp"):
        stale.unlink(missing_ok=True)
    _save_durable(state, path)
    tmp_last = path.parent / f".{LAST}.{os.getpid()}.tmp"
    try:
        os.symlink(path.name, tmp_last)
    except OSError:  # no symbolic links here: a copy
        shutil.copyfile(path, tmp_last)
    os.replace(tmp_last, path.parent / LAST)
    if keep_last > 0:
        for old in sorted(path.parent.glob("step_*.ckpt"))[:-keep_last]:
            if old != path:
                old.unlink(missing_ok=True)
    return path


def export_weights(checkpoint: str | Path, out: str | Path, with_pose: bool = False) -> Path:
    """A weights-only copy of a checkpoint for inference: its config and depth network (and with ``with_pose`` the
    pose network), no optimiser, scheduler or RNG state. :func:`load_checkpoint` reads it (predict, eval, viz);
    training cannot resume from it."""
    src, out = _checkpoint_file(checkpoint), Path(out)
    if out.exists() and src.exists() and out.resolve() == src.resolve():  # last.ckpt links to its step file
        raise UserError("--out is the checkpoint being exported: it would be replaced by weights only; choose "
                        "another --out", out)
    if out.is_dir():
        raise UserError("is a folder: --out names the weights file to write", out)
    ckpt = load_checkpoint(checkpoint)
    doc = {"format": EXPORT_FORMAT, "step": ckpt.get("step"), "config": ckpt["config"], "depth_net": ckpt["depth_net"]}
    if with_pose:
        if "pose_net" not in ckpt:
            raise UserError("has no pose network (exported without --with-pose): --with-pose cannot add one", src)
        doc["pose_net"] = ckpt["pose_net"]
    out.parent.mkdir(parents=True, exist_ok=True)
    _save_durable(doc, out)
    return out


def _checkpoint_file(path: str | Path) -> Path:
    """The checkpoint file a path names (a run directory means its ``last.ckpt``)."""
    p = Path(path)
    if p.is_dir():
        p = p / CHECKPOINT_DIR / LAST if (p / CHECKPOINT_DIR).is_dir() else p / LAST
    return p


def load_checkpoint(path: str | Path) -> dict[str, Any]:
    """Load a checkpoint written by :func:`save_checkpoint` (a run directory means its ``last.ckpt``).

    :class:`simradar.errors.UserError` (one line naming the file) when it is missing, empty, not a torch file
    (random bytes, text), a truncated or corrupt torch file or not an r4dyn checkpoint (no ``config`` /
    ``depth_net``).
    """
    if is_monodepth2_folder(path) and not _checkpoint_file(path).is_file():
        return monodepth2_checkpoint(path)
    p = _checkpoint_file(path)
    if not p.is_file():
        raise UserError(f"no checkpoint at {p}")
    try:  # weights_only: tensors and plain values only, so a crafted file cannot run code on load
        ckpt = torch.load(p, map_location="cpu", weights_only=True)
    except OSError as exc:  # permission, I/O: the file is there but cannot be read
        raise UserError(f"cannot read checkpoint ({exc.strerror or type(exc).__name__})", p) from None
    except Exception as exc:  # UnpicklingError, EOFError, RuntimeError (zip), ...: said in user terms, not pickle's
        unsafe = (isinstance(exc, pickle.UnpicklingError) and "Weights only load failed" in str(exc)
                  and _is_torch_archive(p))  # a whole torch file that holds objects beyond tensors and values
        if unsafe and "numpy" in str(exc):  # an older r4dyn's pickled numpy RNG state
            raise UserError("written by an older r4dyn (its RNG state is a pickled numpy object, which a safe load "
                            "refuses); if you trust the file, convert it once with `r4dyn upgrade-checkpoint "
                            f"{p} --out NEW.ckpt`", p) from None
        if unsafe:
            raise UserError("refused: the checkpoint holds pickled objects beyond tensors and plain values (a safe "
                            "load does not run them)", p) from None
        raise UserError(f"cannot read checkpoint: not an r4dyn checkpoint ({_unreadable_why(p)})", p) from None
    if not isinstance(ckpt, dict) or "config" not in ckpt or "depth_net" not in ckpt:
        raise UserError("not an r4dyn checkpoint (a torch file without config / depth_net)", p)
    return ckpt


def monodepth2_checkpoint(folder: str | Path) -> dict[str, Any]:
    """A Monodepth2 model folder (``encoder.pth`` + ``depth.pth``, with ``pose_encoder.pth`` + ``pose.pth`` when
    present) as a weights-only checkpoint: the ``monodepth2`` preset's config at the model's training size (its
    ``encoder.pth`` entries; median-scaled evaluation, as Monodepth2's mono models need), our networks' state dicts
    (:func:`r4dyn.models.monodepth2.load_monodepth2`). So predict, eval, viz and export take a released model's
    folder as they take a run."""
    folder = Path(folder)
    w, h = monodepth2_size_wh(folder)
    try:
        cfg = load_preset("monodepth2").replace({"data.size_wh": (w, h)})
    except ValueError as exc:  # a training size the network cannot take (not a multiple of 32)
        raise UserError(f"encoder.pth gives the training size {w}x{h}: {exc}", folder) from None
    depth = DepthNet(None, radar_input=False)
    pose = PoseNet(None) if (folder / "pose_encoder.pth").is_file() and (folder / "pose.pth").is_file() else None
    load_monodepth2(depth, pose, folder)
    out = {"format": EXPORT_FORMAT, "step": None, "config": cfg.to_dict(), "depth_net": depth.state_dict(),
           "source": f"Monodepth2 model folder {folder}"}
    if pose is not None:
        out["pose_net"] = pose.state_dict()
    return out


def upgrade_checkpoint(path: str | Path, out: str | Path) -> Path | None:
    """Write to ``out`` (a new file, atomically) the checkpoint ``path`` of an older r4dyn, whose RNG state is pickled
    numpy / Python objects, in the safe layout (:func:`capture_rng_state`'s); returns ``out``, or None when ``path``
    already loads safely (nothing written). ``path`` is never touched and an existing ``out`` is refused. This is the
    one load that runs the file's pickle (``weights_only=False``): call it only on files you trust. A run directory
    means its ``last.ckpt``."""
    p, o = _checkpoint_file(path), Path(out)
    if not p.is_file():
        raise UserError(f"no checkpoint at {p}")
    if o.exists():
        raise UserError("exists: --out names a new file (the upgrade never writes over one)", o)
    try:
        load_checkpoint(p)
        return None
    except UserError:
        pass
    try:
        ckpt = torch.load(p, map_location="cpu", weights_only=False)
    except Exception:
        raise UserError(f"cannot read checkpoint: not an r4dyn checkpoint ({_unreadable_why(p)})", p) from None
    if not isinstance(ckpt, dict) or "config" not in ckpt or "depth_net" not in ckpt:
        raise UserError("not an r4dyn checkpoint (a torch file without config / depth_net)", p)
    rng = ckpt.get("rng")
    if isinstance(rng, dict) and isinstance(rng.get("numpy"), tuple):
        ckpt["rng"] = _plain_rng(rng["torch"], rng["numpy"], rng["python"])
    o.parent.mkdir(parents=True, exist_ok=True)
    _save_durable(ckpt, o)
    load_checkpoint(o)  # safe now (a UserError if it still holds other objects)
    return o


def require_training_state(ckpt: dict[str, Any], path: str | Path, verb: str) -> dict[str, Any]:
    """``ckpt`` when it holds a training state (optimiser, scheduler, RNG); a UserError naming ``path`` for exported
    weights (:func:`export_weights`), from which training cannot ``verb`` (resume, fork)."""
    if "optimizer" not in ckpt:
        raise UserError(f"{path} holds exported weights, not a training state: training cannot {verb} from it")
    return ckpt


def _is_torch_archive(path: Path) -> bool:
    with open(path, "rb") as f:
        return f.read(4) == b"PK\x03\x04"


def _unreadable_why(path: Path) -> str:
    """Why torch.load failed, from the file's first bytes (read only then): torch writes a zip archive (or, before
    torch 1.6, a pickle starting 0x80)."""
    with open(path, "rb") as f:
        head = f.read(4)
    if not head:
        return "empty file"
    if head.startswith((b"PK\x03\x04", b"\x80")):
        return "truncated or corrupt torch file"
    if head.lstrip()[:1] in (b"{", b"[") and path.suffix.lower() == ".json":
        return "a JSON file; a metrics.json is read by r4dyn eval --compare"
    return "not a torch file"
