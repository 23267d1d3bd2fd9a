"""A prepared cache on disk: the base items of a nuScenes dataset at network resolution, written once by
``r4dyn cache`` and read by training (``r4dyn train --cache DIR``) instead of the JPEGs and radar PCDs.

A base item (:meth:`r4dyn.data.base.DepthDataset.base_item`: the three images resized, intrinsics, odometry,
radar maps, boxes, LiDAR depth) is a pure function of the dataroot, the table set and the fields of the
:class:`r4dyn.data.spec.DataSpec` that shape items (all but augmentation, its seed and the choice of targets). The
cache stores one file per CAM_FRONT sample_data token, ``items/<token>.pt``, and ``cache.json`` with that key: a
run reads the cache only when its spec can be served by the cache's (:func:`cache_mismatches`) and the table set's
fingerprint is the same, so a stale or foreign cache is refused, never read. Augmentation (flip, colour jitter) is
drawn on the fly as before: a run on the cache gets exactly the items of a run on the JPEGs (tested key by key).

Layout of an item file (``torch.load(weights_only=True)``): a dict of the item's keys; images as uint8 (3, H, W)
(``x / 255`` in float32 is what the JPEG path yields, and uint8 -> float32 / 255 restores it bit for bit); maps
that are mostly one value (radar depth, masks, source pixels) as ``{"sparse": shape, "fill", "index", "value"}``;
other tensors and strings as they are. About 1.7 MB per item at 576x320.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
from collections.abc import Callable
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import torch
from torch import Tensor

from r4dyn.data import sample as S
from r4dyn.data.base import DepthDataset
from r4dyn.data.spec import DataSpec
from simradar.errors import UserError
from simradar.io.atomic import atomic_write_bytes, atomic_write_text
from simradar.io.owned import FINGERPRINT_KEY

__all__ = ["MANIFEST", "PreparedItems", "cache_mismatches", "check_cache_out", "item_spec_key", "tables_fingerprint",
           "write_cache"]

MANIFEST = "cache.json"
FORMAT = 1
TOOL = "r4dyn cache"
IMAGE_KEYS = (S.IMAGE, S.IMAGE_PREV, S.IMAGE_NEXT)
#: DataSpec fields that do not change an item's bytes: augmentation is drawn when an item is read, the target
#: selection decides which items exist (the cache is keyed by token), the seeds enter through effective_radar_seed.
_NOT_ITEM_FIELDS = ("augment", "seed", "radar_seed", "day_clear_only", "use_sweeps", "target_stride")
#: A tensor is stored sparse when at most this share of its values differs from its most common one.
_SPARSE_SHARE = 0.25


def item_spec_key(spec: DataSpec) -> dict[str, Any]:
    """The fields of ``spec`` that decide an item's bytes (JSON-ready), with the effective radar seed."""
    out = {k: v for k, v in asdict(spec).items() if k not in _NOT_ITEM_FIELDS}
    out["size_wh"] = list(spec.size_wh)
    out["effective_radar_seed"] = spec.effective_radar_seed
    return out


def cache_mismatches(cache: DataSpec, want: DataSpec) -> list[str]:
    """The fields in which a cache built with ``cache`` cannot serve a run with ``want``: those of
    :meth:`DataSpec.mismatches` (size, and each part the run uses) plus the two that shape every item, the pixel
    convention and the JPEG decode."""
    out = cache.mismatches(want)
    out += [f for f in ("half_pixel", "reduced_decode") if getattr(cache, f) != getattr(want, f)]
    if want.lidar_supervision and not cache.lidar_supervision:
        out.append("lidar_supervision")
    return sorted(set(out))


def tables_fingerprint(dataroot: str | os.PathLike, version: str) -> str:
    """sha1 of the table set's JSON files (names and bytes): a rewritten table set (another ``simradar nuscenes``
    run, a new version) makes a new key."""
    h = hashlib.sha1()
    for p in sorted((Path(dataroot) / version).glob("*.json")):
        h.update(p.name.encode())
        with p.open("rb") as f:  # chunked: full nuScenes' sample_data.json is hundreds of MB
            for block in iter(lambda: f.read(1 << 24), b""):
                h.update(block)
    return h.hexdigest()


def _boxes_fingerprint(spec: DataSpec) -> str | None:
    return None if spec.boxes_file is None else hashlib.sha1(Path(spec.boxes_file).read_bytes()).hexdigest()


def _pack(value: Any, key: str) -> Any:
    if not isinstance(value, Tensor):
        return value
    if key in IMAGE_KEYS:
        return {"uint8": (value * 255.0).round_().to(torch.uint8)}
    flat = value.reshape(-1)
    if flat.numel() >= 1024:
        values, counts = torch.unique(flat, return_counts=True)
        fill = values[counts.argmax()]
        index = torch.nonzero(flat != fill).reshape(-1)
        if len(index) <= _SPARSE_SHARE * flat.numel():
            return {"sparse": list(value.shape), "fill": fill.reshape(()), "index": index.to(torch.int32),
                    "value": flat[index]}
    return value


def _unpack(value: Any) -> Any:
    if not isinstance(value, dict):
        return value
    if "uint8" in value:
        return value["uint8"].float().div_(255.0)
    out = torch.full(tuple(value["sparse"]), value["fill"].item(), dtype=value["fill"].dtype).reshape(-1)
    out[value["index"].long()] = value["value"]
    return out.reshape(value["sparse"])


def encode_item(item: dict[str, Any]) -> bytes:
    """The bytes of one item file (module docstring)."""
    buf = io.BytesIO()
    torch.save({k: _pack(v, k) for k, v in item.items()}, buf)
    return buf.getvalue()


def decode_item(data: bytes, path: Path) -> dict[str, Any]:
    try:
        packed = torch.load(io.BytesIO(data), map_location="cpu", weights_only=True)
    except Exception as exc:  # a truncated or foreign file: one line naming it
        raise UserError(f"not a readable cache item ({str(exc).splitlines()[0][:120]})", path) from None
    if not isinstance(packed, dict):
        raise UserError("not a cache item (no key dict)", path)
    return {k: _unpack(v) for k, v in packed.items()}


def _manifest(dataset) -> dict[str, Any]:
    return {FINGERPRINT_KEY: TOOL, "format": FORMAT, "dataroot": str(Path(dataset.dataroot).resolve()),
            "version": dataset.version, "tables": tables_fingerprint(dataset.dataroot, dataset.version),
            "boxes_file_sha1": _boxes_fingerprint(dataset.spec), "spec": item_spec_key(dataset.spec)}


def _read_manifest(cache_dir: Path) -> dict[str, Any]:
    path = cache_dir / MANIFEST
    if not path.is_file():
        raise UserError(f"no {MANIFEST}: not a cache written by `{TOOL}`", cache_dir)
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        raise UserError(f"unreadable ({exc})", path) from None
    if not isinstance(doc, dict) or doc.get(FINGERPRINT_KEY) != TOOL or doc.get("format") != FORMAT:
        raise UserError(f"not a format-{FORMAT} cache of `{TOOL}`", path)
    return doc


def _spec_of(doc: dict[str, Any], path: Path) -> DataSpec:
    key = dict(doc["spec"])
    seed = key.pop("effective_radar_seed")
    names = {f.name for f in fields(DataSpec)}
    try:
        return DataSpec(**{k: v for k, v in key.items() if k in names}, radar_seed=seed)
    except (TypeError, ValueError) as exc:
        raise UserError(f"its data spec is not one this r4dyn reads ({exc})", path) from None


def check_cache_out(dataset, out_dir: str | os.PathLike, manifest: dict[str, Any] | None = None) -> dict[str, Any]:
    """The manifest of a cache of ``dataset`` in ``out_dir`` (``manifest``: one computed before, so the table set is
    not hashed again); UserError (one line) unless ``out_dir`` is new, empty (but for a lock file) or a cache of the
    same key (then :func:`write_cache` completes it)."""
    out = Path(out_dir)
    manifest = dict(manifest) if manifest is not None else _manifest(dataset)
    if out.exists() and not out.is_dir():
        raise UserError("--out exists and is not a directory", out)
    if (out / MANIFEST).exists():
        old = _read_manifest(out)
        differ = [k for k in ("dataroot", "version", "tables", "boxes_file_sha1") if old.get(k) != manifest[k]]
        spec_old = old.get("spec") if isinstance(old.get("spec"), dict) else {}
        differ += [f"data.{k}" for k, v in manifest["spec"].items() if spec_old.get(k) != v]
        if differ:
            raise UserError(f"--out {out} holds a cache of other data or settings ({', '.join(differ)} differ): "
                            "choose another --out")
    elif out.is_dir() and any(q.name != ".lock" for q in out.iterdir()):  # the caller's folder_lock
        raise UserError(f"--out {out} is not empty and holds no {MANIFEST}: choose a new folder")
    return manifest


def write_cache(dataset, out_dir: str | os.PathLike, split: str,
                progress: Callable[[int, int, int], None] | None = None,
                manifest: dict[str, Any] | None = None) -> dict[str, int]:
    """Write the base item of every index of ``dataset`` (a :class:`r4dyn.data.NuScenesDepth`) under ``out_dir``;
    resumable: items already there are kept (a rerun after a crash writes the rest), each file is written whole
    (temporary name, then rename). ``out_dir`` must be new, empty, or a cache of the same key (else UserError; checked
    again here, under the caller's lock). ``manifest``: the one :func:`check_cache_out` returned. ``progress(done,
    total, written)`` after each item. Returns ``{"items", "written", "kept"}``."""
    out = Path(out_dir)
    manifest = check_cache_out(dataset, out, manifest)
    items_dir = out / "items"
    items_dir.mkdir(parents=True, exist_ok=True)
    tokens = [token for token, _ in dataset.items]
    before = _read_manifest(out) if (out / MANIFEST).exists() else {}
    manifest["splits"] = sorted({*before.get("splits", []), split})  # a cache may be completed split by split
    manifest["tokens"] = sorted({*before.get("tokens", []), *tokens})
    atomic_write_text(out / MANIFEST, json.dumps(manifest, indent=1))
    written = 0
    for i, token in enumerate(tokens):
        path = items_dir / f"{token}.pt"
        if not path.is_file():
            atomic_write_bytes(path, encode_item(dataset.base_item(i)))
            written += 1
        if progress is not None:
            progress(i + 1, len(tokens), written)
    return {"items": len(tokens), "written": written, "kept": len(tokens) - written}


class PreparedItems(DepthDataset):
    """The items of ``dataset`` (a :class:`r4dyn.data.NuScenesDepth`, which still lists the items and draws the
    augmentation) with their base items read from the cache ``cache_dir``. UserError (one line) when the cache is
    of another dataroot, table set, boxes file or an item spec that cannot serve ``dataset.spec``, or lacks an item
    of the dataset."""

    def __init__(self, dataset, cache_dir: str | os.PathLike) -> None:
        self.cache_dir = Path(cache_dir)
        doc = _read_manifest(self.cache_dir)  # refuses a file without this tool's fingerprint
        path = self.cache_dir / MANIFEST
        here = _manifest(dataset)
        for k, what in (("dataroot", "another dataroot"), ("version", "another table set"),
                        ("tables", "other tables (rewritten since the cache was made)"),
                        ("boxes_file_sha1", "another boxes file")):
            if doc.get(k) != here[k]:
                raise UserError(f"--cache {self.cache_dir} was built from {what} ({k} {doc.get(k)} vs "
                                f"{here[k]}): rebuild it with `r4dyn cache`")
        cache_spec = _spec_of(doc, path)
        problems = cache_mismatches(cache_spec, dataset.spec)
        if problems:
            raise UserError(f"--cache {self.cache_dir} was built for other settings "
                            f"({', '.join('data.' + p for p in problems)}): rebuild it with `r4dyn cache`")
        missing = [t for t, _ in dataset.items if not (self.cache_dir / "items" / f"{t}.pt").is_file()]
        if missing:
            raise UserError(f"--cache {self.cache_dir} lacks {len(missing)} of the {len(dataset)} items of this run "
                            f"(first {missing[0]}): rerun `r4dyn cache` with this run's split")
        self.dataset = dataset
        self.spec = dataset.spec
        self.cache_spec = cache_spec
        self.items = dataset.items
        self.nusc = dataset.nusc  # validation reuses the loaded tables

    def __len__(self) -> int:
        return len(self.dataset)

    def summary(self) -> str:
        return f"{self.dataset.summary()}; base items read from the cache {self.cache_dir}"

    def base_item(self, index: int) -> dict[str, Tensor | str]:
        token = self.items[index][0]
        path = self.cache_dir / "items" / f"{token}.pt"
        try:
            data = path.read_bytes()
        except OSError as exc:
            raise UserError(f"cannot read the cache item ({exc.strerror})", path) from None
        item = decode_item(data, path)
        if item.get(S.SAMPLE_TOKEN) != token:
            raise UserError(f"holds the item of {item.get(S.SAMPLE_TOKEN)!r}, not {token!r}", path)
        return {k: v for k, v in item.items() if k not in self._unused_keys}

    @property
    def _unused_keys(self) -> set[str]:
        """Keys of the parts the cache carries and this run's spec does not switch on (a cache built for r4dyn-li
        serves a baseline run with the baseline's keys)."""
        out: set[str] = set()
        if not self.spec.radar_supervision:
            out |= {*S.RADAR_SUPERVISION_KEYS, S.RADAR_WEIGHT}
        if not self.spec.radar_input:
            out |= set(S.RADAR_INPUT_KEYS)
        if not self.spec.lidar_supervision:
            out.add(S.LIDAR_DEPTH)
        return out
