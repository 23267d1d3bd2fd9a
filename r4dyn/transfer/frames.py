"""Which KITTI raw frames the transfer study evaluates.

A frame is usable when :class:`r4dyn.data.kitti.KittiDepth` yields it: frames t-1 and t+1 exist in the same drive
and all three have an OXTS pose. Selections:

- default: every usable frame of every drive under the root, in drive then frame order;
- a split file (``--files LIST``), lines ``2011_09_26/2011_09_26_drive_0001_sync 0000000005 l`` as in the
  Eigen / Monodepth2 split files; only side 'l' (image_02) is supported;
- ``--split eigen_zhou_val``: Monodepth2's ``splits/eigen_zhou/val_files.txt``, which is not shipped here, so it
  is read from ``--split-dir``.

``--max-frames N`` keeps N frames evenly spaced over the selection (first and last included).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from simradar.errors import UserError

__all__ = ["SPLITS", "Frame", "parse_split_lines", "select_frames", "split_file", "subsample",
           "usable_frames"]

# split name -> candidate paths relative to --split-dir (Monodepth2's splits/ layout first)
SPLITS: dict[str, tuple[str, ...]] = {
    "eigen_zhou_val": ("eigen_zhou/val_files.txt", "eigen_zhou_val.txt", "eigen_zhou_val_files.txt"),
}




@dataclass(frozen=True)
class Frame:
    """One evaluated frame: the drive (a `simradar.sources.kitti.RawDrive`) and the 10-digit frame number."""

    drive: object
    frame: int

    @property
    def token(self) -> str:
        """'2011_09_26_drive_0001_sync/0000000005', KittiDepth's sample_token."""
        return f"{self.drive.name}/{self.frame:010d}"


def parse_split_lines(text: str, source: str = "split file") -> list[tuple[str, int]]:
    """[(drive folder name, frame number)] from split-file text; blank lines are skipped.

    Each line: ``DATE/DRIVE_sync FRAME SIDE`` (SIDE 'l' = image_02; 'r' is rejected, KittiDepth reads image_02).
    """
    out: list[tuple[str, int]] = []
    for n, line in enumerate(text.splitlines(), start=1):
        parts = line.split()
        if not parts:
            continue
        if len(parts) != 3:
            raise UserError(f"{source}:{n}: expected 'DATE/DRIVE_sync FRAME l', got {line.strip()!r}")
        folder, frame, side = parts
        if side != "l":
            raise UserError(f"{source}:{n}: side {side!r} not supported (only 'l' = image_02)")
        if not frame.isdigit():
            raise UserError(f"{source}:{n}: frame {frame!r} is not a number")
        out.append((Path(folder).name, int(frame)))
    return out


def split_file(split: str, split_dir: str | Path | None) -> Path:
    """The file of a named split under ``split_dir`` (UserError when unknown, not given or missing)."""
    if split not in SPLITS:
        raise UserError(f"unknown split {split!r} (known: {', '.join(SPLITS)})")
    if split_dir is None:
        raise UserError(f"the {split} split file is not shipped (it cannot be downloaded here): pass --split-dir "
                         f"DIR holding {SPLITS[split][0]} (Monodepth2's splits/ folder) or --files LIST")
    for rel in SPLITS[split]:
        path = Path(split_dir) / rel
        if path.is_file():
            return path
    raise UserError(f"no {SPLITS[split][0]} for split {split} in {split_dir}")


def usable_frames(root: str | Path) -> list[Frame]:
    """Every usable frame under a KITTI raw root, in drive then frame order (see the module docstring)."""
    # torch and scipy only when frames are read: this module is imported to build `r4dyn --help`
    from r4dyn.data.kitti import usable_items
    from simradar.sources.kitti import drive_world_poses, find_raw_drives

    drives = find_raw_drives(root)
    with_images = [d for d in drives if (Path(d.path) / "image_02" / "data").is_dir()]
    if drives and not with_images:  # e.g. a LiDAR-only excerpt: velodyne, OXTS and calibration, no camera
        raise UserError(f"no drive under {root} has camera images (image_02/data); the transfer study needs them "
                        "(`simradar demo` and `simradar synth OUT --format kitti` write KITTI-raw drives with images)")
    drives = with_images
    return [Frame(drives[d_i], f) for d_i, f in usable_items(drives, [drive_world_poses(d) or {} for d in drives])]


def select_frames(usable: Sequence[Frame], wanted: Sequence[tuple[str, int]] | None) -> tuple[list[Frame], int]:
    """(selected frames in ``wanted`` order, number of wanted frames that are not usable); all when None."""
    if wanted is None:
        return list(usable), 0
    by_key = {(f.drive.name, f.frame): f for f in usable}
    picked: list[Frame] = []
    seen: set[tuple[str, int]] = set()
    missing = 0
    for key in wanted:
        if key in seen:
            continue
        seen.add(key)
        if key in by_key:
            picked.append(by_key[key])
        else:
            missing += 1
    return picked, missing


def subsample(frames: Sequence[Frame], max_frames: int | None) -> list[Frame]:
    """At most ``max_frames`` frames evenly spaced over ``frames`` (all when None or enough)."""
    if max_frames is None or len(frames) <= max_frames:
        return list(frames)
    if max_frames <= 0:
        return []
    idx = np.unique(np.round(np.linspace(0, len(frames) - 1, max_frames)).astype(int))
    return [frames[i] for i in idx]
