"""The merge / check step of a sharded conversion (``simradar merge OUT``): after the N jobs of ``--shard I/N``
(a SLURM array, say) wrote into one output tree, check that every sweep was converted exactly once by shards
that ran with the same settings, and write the folder's ``meta.json`` as one unsharded run would.

A shard's meta (``meta.shard-I-of-N.json``; ``<CHANNEL>_meta.shard-I-of-N.json`` at a nuScenes output root)
records its settings, its frame count and the number of sweeps of its folder over all shards. A folder merges
when all N metas are there, their settings agree (tool, version, seed, config, mount, options but the worker
count), their frame counts add up to that number, and the folder holds exactly that many finished sweeps (PCD
and sidecar, the PCD of the size its sidecar's point count gives). The merged meta's summary is computed from
the sidecars, so it equals an unsharded run's but for the timing (the shards' seconds added).
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from simradar.errors import UserError
from simradar.runner import summarise, sweep_summary, write_meta

__all__ = ["MergeResult", "merge_shards"]

_SHARD_META = re.compile(r"^(?P<prefix>(?:[A-Z0-9_]+_)?)meta\.shard-(?P<i>\d+)-of-(?P<n>\d+)\.json$")
#: Meta fields every shard of one conversion must share (``options`` is compared without ``workers``).
_AGREE = ("tool", "version", "seed", "config", "layout", "T_velo_from_radar", "root", "dataroot", "table_version",
          "frame", "model", "channel")


@dataclass(frozen=True)
class MergeResult:
    """One merged folder: its meta, shard count, sweeps."""

    meta_path: Path
    shards: int
    sweeps: int


def _sweep_files(folder: Path, prefix: str) -> list[tuple[Path, Path]]:
    """(PCD, sidecar) of every sweep a conversion writes in ``folder``: ``data/`` + ``provenance/`` (KITTI), or
    ``samples|sweeps/<CHANNEL>/`` + ``<CHANNEL>_PROVENANCE/`` (nuScenes, ``prefix`` ``<CHANNEL>_``)."""
    if not prefix:
        return [(p, folder / "provenance" / (p.stem + ".npy")) for p in sorted((folder / "data").glob("*.pcd"))]
    channel = prefix[:-1]
    out = []
    for split in ("samples", "sweeps"):
        for p in sorted((folder / split / channel).glob("*.pcd")):
            out.append((p, folder / split / f"{channel}_PROVENANCE" / (p.name[: -len(".pcd")] + ".npy")))
    return out


def _load_metas(folder: Path, prefix: str, n: int) -> list[dict]:
    metas = []
    for i in range(n):
        path = folder / f"{prefix}meta.shard-{i}-of-{n}.json"
        if not path.is_file():
            raise UserError(f"shard {i} of {n} has no {path.name}: that job did not finish (rerun it with --shard "
                            f"{i}/{n})", folder)
        try:
            metas.append(json.loads(path.read_text()))
        except (OSError, UnicodeDecodeError, ValueError) as exc:
            raise UserError(f"unreadable shard meta ({exc})", path) from None
    return metas


def _merge_folder(folder: Path, prefix: str, n: int) -> MergeResult:
    metas = _load_metas(folder, prefix, n)
    first = metas[0]
    for i, m in enumerate(metas[1:], start=1):
        differ = [k for k in _AGREE if m.get(k) != first.get(k)]
        opts = [{k: v for k, v in (x.get("options") or {}).items() if k != "workers"} for x in (first, m)]
        if opts[0] != opts[1]:
            differ.append("options")
        if differ:
            raise UserError(f"shard {i} of {n} ran with other settings than shard 0 ({', '.join(differ)}): "
                            "rerun it with the same options", folder)
    expected = {m.get("sweeps_all_shards") for m in metas}
    if len(expected) != 1 or None in expected:
        raise UserError("the shard metas do not say how many sweeps the folder holds (written by a simradar before "
                        "merge existed?): rerun the shards", folder)
    total = expected.pop()
    frames = sum(int(m["summary"]["frames"]) for m in metas)
    if frames != total:
        raise UserError(f"the {n} shards converted {frames} sweeps, the folder has {total}: a shard ran on other "
                        f"input, or twice", folder)
    files = _sweep_files(folder, prefix)
    summaries = []
    for pcd, side in files:
        summary = sweep_summary(pcd, side)  # the test a resumed run uses to skip a finished sweep
        if summary is None:
            raise UserError(f"sweep {pcd.name} is not whole (no readable sidecar {side.name}, or a size other than "
                            "its points give): rerun its shard", folder)
        summaries.append(summary)
    if len(files) != total:
        raise UserError(f"the folder holds {len(files)} finished sweeps, the shards account for {total}", folder)
    ref_wh = tuple(first["config"]["density"]["reference_wh"])
    seconds = sum(float(m["summary"].get("seconds", 0.0)) for m in metas)
    meta = {k: v for k, v in first.items() if k not in ("summary", "shard", "sweeps_all_shards")}
    meta.update({"shard": [0, 1], "merged_from_shards": n, "sweeps_all_shards": total,
                 "summary": summarise(summaries, ref_wh, seconds, 0)})
    meta["options"] = {**(first.get("options") or {}), "workers": sorted({(m.get("options") or {}).get("workers")
                                                                          for m in metas} - {None})}
    tables = [m["tables"] for m in metas if "tables" in m]  # the shard that found every sweep written wrote them
    if tables:
        meta["tables"] = tables[0]
    path = folder / f"{prefix}meta.json"
    write_meta(path, meta)
    return MergeResult(path, n, total)


def merge_shards(out: str | Path) -> list[MergeResult]:
    """Check and merge every sharded folder under ``out`` (module docstring); UserError (one line naming the folder
    and the problem) at the first that does not merge. Folders whose shards disagree on N are refused."""
    out = Path(out)
    if not out.is_dir():
        raise UserError("not a folder", out)
    groups: dict[tuple[Path, str], set[int]] = {}
    for path in sorted(out.rglob("*meta.shard-*-of-*.json")):
        m = _SHARD_META.match(path.name)
        if m:
            groups.setdefault((path.parent, m["prefix"]), set()).add(int(m["n"]))
    if not groups:
        raise UserError("holds no shard metas (meta.shard-I-of-N.json): nothing to merge", out)
    results = []
    for (folder, prefix), ns in sorted(groups.items()):
        if len(ns) > 1:
            raise UserError(f"holds shards of {sorted(ns)} shard runs: remove the metas of the runs you gave up",
                            folder)
        results.append(_merge_folder(folder, prefix, ns.pop()))
    return results
