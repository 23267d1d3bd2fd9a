"""Start from Monodepth2's released weights: its four files mapped onto :class:`DepthNet` and :class:`PoseNet`.

A Monodepth2 model folder holds ``encoder.pth`` (the depth encoder: ``encoder.<torchvision ResNet names>`` plus
the ``height``, ``width`` and ``use_stereo`` entries of its training size), ``depth.pth`` (its decoder:
``decoder.<k>.conv.conv.*`` for the ten conv blocks, k = 0..9 in the order upconv(4, 0), upconv(4, 1), upconv(3,
0), ..., upconv(0, 1), and ``decoder.<10 + s>.conv.*`` for the disparity heads of scales s = 0..3),
``pose_encoder.pth`` (the 6-channel pose encoder, same names) and ``pose.pth`` (``net.0`` squeeze, ``net.1`` and
``net.2`` the 3x3 convs, ``net.3`` the output conv: 12 outputs in the published models, whose trainer predicts two
frames; the first frame's 6 are taken). The names and shapes are those of Monodepth2's published layout; the mapping
is checked against a folder of exactly those names and shapes (no network here to fetch a released model). A radar
branch, when the config has one, keeps its random start. Use it with ``--set model.init_from=monodepth2:DIR``.
"""

from __future__ import annotations

from pathlib import Path

from torch import nn

from r4dyn.models.loading import state_mismatch
from r4dyn.models.state_file import read_state_dict
from simradar.errors import UserError

__all__ = ["FILES", "is_monodepth2_folder", "load_monodepth2", "monodepth2_size_wh", "monodepth2_state_dicts"]

FILES = ("encoder.pth", "depth.pth", "pose_encoder.pth", "pose.pth")
_META = ("height", "width", "use_stereo")
_POSE = {"squeeze": "net.0", "conv1": "net.1", "conv2": "net.2", "out": "net.3"}


def _decoder_names() -> dict[str, str]:
    """Our DepthDecoder parameter prefixes -> Monodepth2's."""
    out, k = {}, 0
    for i in range(4, -1, -1):
        for j in (0, 1):
            out[f"upconv{j}.{i}.conv"] = f"decoder.{k}.conv.conv"
            k += 1
    for s in range(4):
        out[f"dispconv.{s}"] = f"decoder.{10 + s}.conv"
    return out


def _rename(state: dict, table: dict[str, str]) -> dict:
    out = {}
    for key, value in state.items():
        prefix, _, leaf = key.rpartition(".")
        if prefix not in table:
            raise KeyError(key)
        out[f"{table[prefix]}.{leaf}"] = value
    return out


def monodepth2_state_dicts(depth_net: nn.Module, pose_net: nn.Module) -> dict[str, dict]:
    """The four Monodepth2 files' contents for our networks (the inverse of :func:`load_monodepth2`)."""
    enc = {f"encoder.{k}": v for k, v in depth_net.encoder.state_dict().items()}
    enc.update(height=192, width=640, use_stereo=False)
    pose_enc = {f"encoder.{k}": v for k, v in pose_net.encoder.state_dict().items()}
    return {"encoder.pth": enc, "depth.pth": _rename(depth_net.decoder.state_dict(), _decoder_names()),
            "pose_encoder.pth": pose_enc, "pose.pth": _rename(pose_net.decoder.state_dict(), _POSE)}


def _read(folder: Path, name: str) -> dict:
    if not (folder / name).is_file():
        raise UserError(f"no {name} in the Monodepth2 model folder {folder} (needs {', '.join(FILES)})")
    return read_state_dict(folder / name, "Monodepth2 weights")


def _load(module: nn.Module, state: dict, path: Path) -> None:
    problem = state_mismatch(module, state)
    if problem is not None:  # named tensors and shapes, not torch's first line "Error(s) in loading state_dict"
        raise UserError(f"{path} does not match the ResNet-18 Monodepth2 layout: {problem}")
    module.load_state_dict(state, strict=True)


def _first_frame_pose(pose: dict, decoder: nn.Module, path: Path) -> dict:
    """Monodepth2's trainer builds its pose decoder for two frames (``num_frames_to_predict_for=2``: 12 outputs in
    ``net.3``) and uses only the first frame's transform; ours predicts one. The first six output channels are the
    first frame's (the outputs are viewed as (frames, 6)), so they are what Monodepth2 itself applies."""
    own = decoder.out.weight.shape[0]
    w, b = pose.get("out.weight"), pose.get("out.bias")
    if w is not None and w.shape[0] != own and w.shape[0] % own == 0 and b is not None and b.shape[0] == w.shape[0]:
        pose = {**pose, "out.weight": w[:own], "out.bias": b[:own]}
    elif w is not None and w.shape[0] != own:
        raise UserError(f"{path}: net.3 has {w.shape[0]} outputs, not a multiple of 6 (not a Monodepth2 pose decoder)")
    return pose


def load_monodepth2(depth_net: nn.Module, pose_net: nn.Module | None, folder: str | Path) -> None:
    """Load a Monodepth2 model folder into ``depth_net`` (encoder and decoder) and, unless it is None, ``pose_net``
    (in place). A folder of ``encoder.pth`` and ``depth.pth`` only (how most released models ship) loads with
    ``pose_net=None``. A published two-frame pose decoder gives its first frame (:func:`_first_frame_pose`). A file
    that does not fit is one line naming the tensors and shapes."""
    folder = Path(folder)
    if not folder.is_dir():
        raise UserError(f"Monodepth2 model folder not found: {folder}")
    enc = {k[len("encoder."):]: v for k, v in _read(folder, "encoder.pth").items()
           if k.startswith("encoder.") and not k.startswith("encoder.fc.") and k not in _META}
    _load(depth_net.encoder, enc, folder / "encoder.pth")
    inverse = {v: k for k, v in _decoder_names().items()}
    try:
        dec = _rename(_read(folder, "depth.pth"), inverse)
    except KeyError as exc:
        raise UserError(f"{folder / 'depth.pth'}: unexpected key {exc} (not a Monodepth2 depth decoder)") from None
    _load(depth_net.decoder, dec, folder / "depth.pth")
    if pose_net is None:
        return
    pose_enc = {k[len("encoder."):]: v for k, v in _read(folder, "pose_encoder.pth").items()
                if k.startswith("encoder.") and not k.startswith("encoder.fc.")}
    _load(pose_net.encoder, pose_enc, folder / "pose_encoder.pth")
    try:
        pose = _rename(_read(folder, "pose.pth"), {v: k for k, v in _POSE.items()})
    except KeyError as exc:
        raise UserError(f"{folder / 'pose.pth'}: unexpected key {exc} (not a Monodepth2 pose decoder)") from None
    _load(pose_net.decoder, _first_frame_pose(pose, pose_net.decoder, folder / "pose.pth"), folder / "pose.pth")


def is_monodepth2_folder(path: str | Path) -> bool:
    """A folder holding Monodepth2's ``encoder.pth`` and ``depth.pth`` (a released model or a trained one)."""
    p = Path(path)
    return p.is_dir() and (p / "encoder.pth").is_file() and (p / "depth.pth").is_file()


def monodepth2_size_wh(folder: str | Path) -> tuple[int, int]:
    """The (width, height) a Monodepth2 model was trained at (``encoder.pth``'s entries; 640x192 without them)."""
    enc = _read(Path(folder), "encoder.pth")
    return int(enc.get("width", 640)), int(enc.get("height", 192))
