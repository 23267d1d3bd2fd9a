"""Build a devkit-loadable nuScenes dataroot of one real scene from a public git repository that commits nuScenes
files byte for byte (the way the shared scene-0523 excerpt was made): key frames of the chosen channels, their
tables filtered to the scene, prev/next re-linked over key frames.

  python tools/build_nuscenes_scene.py --git-dir MIRROR.git --commit 612dcc2b087f12bcebf019ce4c38b46fefebde3d \\
      --prefix data --tables v1.0-mini-extract --scene scene-0916 \\
      --official-tables ../shared/data/nuscenes-scene-0523/v1.0-mini --out /work/extra-data/nuscenes-scene-0916

The source used so far: github.com/Dororo99/nuScenes-Minimal-Visualization at commit 612dcc2 (its first commit; later
ones removed ``data/``), which holds scene-0523 and scene-0916 with every key-frame file of all 12 channels and
nine of the thirteen tables. Its scene-0916 key-frame files have the sha256 and size of the official v1.0-mini files
(as the Git LFS pointers of github.com/seena2266/Coding_assignment record them). Missing there and made here:
``attribute.json`` and ``visibility.json`` (copied from ``--official-tables``: the official files), ``log.json``
(one row rebuilt from the log file name: vehicle, date, and the city from its time zone; the exact location is not
in the source) and ``map.json`` with an 8x8 placeholder PNG (the devkit loads the table; nothing here reads the
map). Licence: the nuScenes Terms of Use (CC BY-NC-SA 4.0, non-commercial). Keep the output outside the project.

Fetch the repository first (e.g. ``git clone --bare https://github.com/Dororo99/nuScenes-Minimal-Visualization``).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np

TABLES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor", "category", "instance",
          "sample_annotation")


def git_bytes(git_dir: Path, commit: str, path: str) -> bytes:
    out = subprocess.run(["git", f"--git-dir={git_dir}", "show", f"{commit}:{path}"], capture_output=True)
    if out.returncode != 0:
        raise SystemExit(f"build_nuscenes_scene: {path} not in {git_dir} at {commit}: "
                         f"{out.stderr.decode(errors='replace').strip()}")
    return out.stdout


def relink(records: list[dict]) -> None:
    """prev/next of one channel's records over the kept ones, in time order."""
    records.sort(key=lambda r: r["timestamp"])
    for i, r in enumerate(records):
        r["prev"] = records[i - 1]["token"] if i else ""
        r["next"] = records[i + 1]["token"] if i + 1 < len(records) else ""


def build(args: argparse.Namespace) -> int:
    git_dir, out = Path(args.git_dir), Path(args.out)
    if out.exists() and any(out.iterdir()):
        raise SystemExit(f"build_nuscenes_scene: --out {out} is not empty")
    t = {name: json.loads(git_bytes(git_dir, args.commit, f"{args.prefix}/{args.tables}/{name}.json"))
         for name in TABLES}
    scene = next((s for s in t["scene"] if s["name"] == args.scene), None)
    if scene is None:
        raise SystemExit(f"build_nuscenes_scene: no {args.scene} (scenes: {[s['name'] for s in t['scene']]})")
    samples = [s for s in t["sample"] if s["scene_token"] == scene["token"]]
    sample_tokens = {s["token"] for s in samples}
    sensor = {s["token"]: s for s in t["sensor"]}
    calib = {c["token"]: c for c in t["calibrated_sensor"]}
    channel_of = {tok: sensor[c["sensor_token"]]["channel"] for tok, c in calib.items()}
    kept = [dict(r) for r in t["sample_data"] if r["sample_token"] in sample_tokens and r["is_key_frame"]
            and channel_of[r["calibrated_sensor_token"]] in args.channels]
    by_channel: dict[str, list[dict]] = {}
    for r in kept:
        by_channel.setdefault(channel_of[r["calibrated_sensor_token"]], []).append(r)
    for ch in args.channels:
        if len(by_channel.get(ch, [])) != len(samples):
            raise SystemExit(f"build_nuscenes_scene: {ch} has {len(by_channel.get(ch, []))} key frames, the scene "
                             f"{len(samples)}")
        relink(by_channel[ch])
    anns = [a for a in t["sample_annotation"] if a["sample_token"] in sample_tokens]
    inst_tokens = {a["instance_token"] for a in anns}
    used_calib = {r["calibrated_sensor_token"] for r in kept}
    logfile = Path(kept[0]["filename"]).name.split("__")[0]  # e.g. n015-2018-10-08-15-36-50+0800
    tables = {
        "scene": [scene], "sample": samples, "sample_data": kept,
        "ego_pose": [p for p in t["ego_pose"] if p["token"] in {r["ego_pose_token"] for r in kept}],
        "calibrated_sensor": [c for c in t["calibrated_sensor"] if c["token"] in used_calib],
        "sensor": [s for s in t["sensor"] if s["token"] in {calib[c]["sensor_token"] for c in used_calib}],
        "category": t["category"], "instance": [i for i in t["instance"] if i["token"] in inst_tokens],
        "sample_annotation": anns,
        "log": [{"token": scene["log_token"], "logfile": logfile, "vehicle": logfile.split("-")[0],
                 "date_captured": "-".join(logfile.split("-")[1:4]),
                 "location": "singapore" if logfile.endswith("+0800") else "boston"}],
    }
    map_token = hashlib.md5(f"placeholder map of log {scene['log_token']}".encode()).hexdigest()
    tables["map"] = [{"category": "semantic_prior", "token": map_token, "filename": f"maps/{map_token}.png",
                      "log_tokens": [scene["log_token"]]}]
    version_dir = out / args.version
    version_dir.mkdir(parents=True)
    for name, rows in tables.items():
        (version_dir / f"{name}.json").write_text(json.dumps(rows, indent=0))
    for name in ("attribute", "visibility"):
        shutil.copyfile(Path(args.official_tables) / f"{name}.json", version_dir / f"{name}.json")
    (out / "maps").mkdir()
    (out / "maps" / f"{map_token}.png").write_bytes(cv2.imencode(".png", np.zeros((8, 8), np.uint8))[1].tobytes())
    for r in kept:
        dst = out / r["filename"]
        dst.parent.mkdir(parents=True, exist_ok=True)
        dst.write_bytes(git_bytes(git_dir, args.commit, f"{args.prefix}/{r['filename']}"))
    from nuscenes.nuscenes import NuScenes

    nusc = NuScenes(version=args.version, dataroot=str(out), verbose=False)
    print(f"build_nuscenes_scene: {out}: {args.scene} ({scene['description']}), {len(nusc.sample)} key frames, "
          f"{len(kept)} files of {', '.join(args.channels)}, {len(anns)} annotations; the devkit loads it")
    return 0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--git-dir", required=True, help="a (bare) clone of the source repository")
    ap.add_argument("--commit", required=True)
    ap.add_argument("--prefix", default="data", help="the dataroot inside the repository")
    ap.add_argument("--tables", default="v1.0-mini", help="the tables folder under the prefix")
    ap.add_argument("--scene", required=True)
    ap.add_argument("--channels", nargs="+", default=["CAM_FRONT", "LIDAR_TOP", "RADAR_FRONT"])
    ap.add_argument("--official-tables", required=True, help="a folder with the official attribute.json and "
                                                             "visibility.json")
    ap.add_argument("--version", default="v1.0-mini")
    ap.add_argument("--out", required=True)
    return build(ap.parse_args())


if __name__ == "__main__":
    sys.exit(main())
