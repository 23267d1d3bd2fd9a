"""The simulator's output bytes for fixed inputs and seeds, against recorded hashes: a change of any output byte, of
a PCD, a provenance sidecar, a depth PNG or the synthetic world's radar, fails here. Regenerate the hashes only for
an intended change of the simulator's output, and say so in the commit. Recorded before the "Library first"
refactor (the code of commit 2a57e08), regenerated since for the sensor's reporting fields (pdh0 and rms codes from
the measured tables, dyn_prop from the measured Doppler: PCD bytes only), then for its flagged (invalid /
ambiguous) clusters (PCDs and sidecars, which gained the ``kept`` flag), then for the surface physics (unlabelled
ground as a distributed scatterer, a cell's stronger probe) and the objects the LiDAR misses (nuScenes boxes without
LiDAR points: PCDs and sidecars), then for `simradar nuscenes`' new default (the count follows detection, with the
scene's static map: nuScenes only), then for the map and box points' source indices (numbered past the sweep's
LiDAR points instead of -1: sidecars only)."""

from __future__ import annotations

import hashlib
from pathlib import Path

from kitti_fixtures import make_raw_tree

from simradar.cli.main import main as simradar_main

KITTI_SHA1 = "3d5c305f9354772e207e6ad2acbb4a255235d656"
# The nuScenes conversion and the synthetic world's mesh radar go through numpy's vectorised transcendental functions
# and open3d's Embree ray casting, whose last bits differ between instruction sets: each has one hash per CPU family
# it was recorded on (an Intel Xeon with AVX-512; an AMD EPYC without it, 2026-12-21). Any real change of the output
# changes both. (Issue "Reliability, second round", class D: comparisons with tolerances would replace these.)
NUSCENES_SHA1 = {"34d7956e93b47d3ea7d2cb52fe5ddb850af6efd1", "187dcf5e4f10fea6427a923b97716cdab587bfac"}
SYNTH_RADAR_SHA1 = {"9338d9443d6617af6624308f94fefb57ec6988c6", "b0c7842b8fe2fca45c40a961f2cdd4baf9363910"}


def _tree_sha1(root: Path, patterns: tuple[str, ...]) -> str:
    h = hashlib.sha1()
    files = sorted({p for pat in patterns for p in root.glob(pat) if p.is_file()})
    assert files, f"no files matching {patterns} under {root}"
    for p in files:
        h.update(str(p.relative_to(root)).encode())
        h.update(p.read_bytes())
    return h.hexdigest()


def test_kitti_conversion_bytes(tmp_path):
    tree = make_raw_tree(tmp_path / "kitti", n_frames=3)
    out = tmp_path / "out"
    assert simradar_main(["kitti", str(tree), "--out", str(out), "--seed", "3", "--ghosts", "0.3", "--see-through",
                          "0.2", "--depth-png", "--depth-layout", "legacy"]) == 0
    got = _tree_sha1(out, ("**/radar_sim/data/*.pcd", "**/radar_sim/provenance/*.npy", "**/radar_sim/depth_02/*.png",
                           "**/radar_sim/calib_radar_to_velo.txt"))
    assert got == KITTI_SHA1


def test_depth_completion_layout_holds_the_same_pngs(tmp_path):
    """The default layout is KITTI depth completion's: a stock path pattern finds every frame, and the PNG bytes
    are those of the legacy layout."""
    tree = make_raw_tree(tmp_path / "kitti", n_frames=3)
    args = ["kitti", str(tree), "--seed", "3", "--depth-png"]
    assert simradar_main([*args, "--out", str(tmp_path / "new")]) == 0
    assert simradar_main([*args, "--out", str(tmp_path / "old"), "--depth-layout", "legacy"]) == 0
    old = sorted((tmp_path / "old").glob("**/radar_sim/depth_02/*.png"))
    assert len(old) == 3
    for png in old:
        drive = png.parents[2].relative_to(tmp_path / "old")
        # the depth-completion devkit's pattern: {drive}/proj_depth/{source}/image_02/{frame:010d}.png
        new = tmp_path / "new" / "{}/proj_depth/{}/image_02/{:010d}.png".format(drive, "radar_sim", int(png.stem))
        assert new.read_bytes() == png.read_bytes()
    assert not list((tmp_path / "new").glob("**/depth_02"))


def test_nuscenes_conversion_bytes(synth_root, tmp_path):
    out = tmp_path / "sim"
    assert simradar_main(["nuscenes", str(synth_root), "--version", "v1.0-synth", "--out", str(out), "--seed",
                          "5"]) == 0
    assert _tree_sha1(out, ("samples/RADAR_FRONT_SIM*/*", "sweeps/RADAR_FRONT_SIM*/*")) in NUSCENES_SHA1


def test_synthetic_world_radar_bytes(synth_root):
    assert _tree_sha1(synth_root, ("samples/RADAR_FRONT/*.pcd", "sweeps/RADAR_FRONT/*.pcd")) in SYNTH_RADAR_SHA1
