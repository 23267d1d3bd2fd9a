"""The simulator's output bytes for fixed inputs and seeds, against recorded hashes: a change of any output byte, of
a PCD, a provenance sidecar, a depth PNG or the synthetic world's radar, fails here. Regenerate the hashes only for
an intended change of the simulator's output, and say so in the commit. Recorded before the "Library first"
refactor (the code of commit 2a57e08), regenerated since for the sensor's reporting fields (pdh0 and rms codes from
the measured tables, dyn_prop from the measured Doppler: PCD bytes only), then for its flagged (invalid /
ambiguous) clusters (PCDs and sidecars, which gained the ``kept`` flag), then for the surface physics (unlabelled
ground as a distributed scatterer, a cell's stronger probe) and the objects the LiDAR misses (nuScenes boxes without
LiDAR points: PCDs and sidecars), then for `simradar nuscenes`' new default (the count follows detection, with the
scene's static map: nuScenes only), then for the map and box points' source indices (numbered past the sweep's
LiDAR points instead of -1: sidecars only). Since 2026-12-21 the nuScenes conversion is pinned on the real
scene-0523 instead of the synthetic world, and the synthetic world's ray-cast radar by its figures: ray casting
differs in the last bits between CPUs, so a hash of it holds on one machine only. Since 2026-12-24 the depth PNGs
put a point on pixel floor(uv + 0.5) (the toolkit's one pixel convention, centres at integers; floor(uv) before):
KITTI depth PNGs only, the PCDs and sidecars are unchanged (compared). Since 2026-12-24 (issue "simradar
generalizes") the azimuth error folds back inside the near beam's +-60 deg (it put clusters at up to 74 deg): PCDs
of the KITTI and scene-0523 conversions; on scene-0523 54 of 5000 points in 29 of 40 sweeps changed, all at the
edge (old azimuths 60-72 deg) or records reordered by them; the synthetic world's figures are unchanged. Since
2026-12-24 (the same issue) a cluster's validity without a density target comes from a logistic model of the ARS's
flag reasons (range, RCS, stronger clusters within 4 m, azimuth) and a flagged cluster's codes from the table of its
kind (beside a stronger cluster or alone): PCDs of the scene-0523 conversion (which kept set changes) and of the
KITTI one (there only the flagged rows' codes: every kept row, every position, velocity and RCS, the sidecars and
depth PNGs compared equal); the synthetic world's figures are unchanged. Since 2026-12-24 (the same issue) an
annotated object's class RCS is shared by the cluster squares its cells occupy (10 log10 n less per cell): the KITTI
and scene-0523 conversions (PCDs, sidecars, depth PNGs); the synthetic world's mesh radar keeps its own RCS (figures
unchanged). Since 2026-12-24 (the same issue) unlabelled structure is a distributed scatterer, sigma0 x its cell's
span (height x cross-range) x cos incidence, instead of a point target of one base RCS: the KITTI and scene-0523
conversions; both hashes the same with numpy's vector paths off (AMD EPYC); the synthetic world's figures
unchanged. Since 2026-12-25 (issue "Speed") the point transforms and the small pose products are float multiplies
and adds in a fixed order (``affine_rows``, ``matmul_portable``) instead of BLAS products, whose kernel OpenBLAS
picks per CPU: the scene-0523 hash had failed under OpenBLAS's non-FMA kernels (Prescott, Nehalem, SandyBridge,
Atom). scene-0523 conversion only, last bits: 631 of 4957 records differ in vx_comp / vy_comp (at most 4.6e-6 m/s)
and one in RCS (one 0.5 dB step), the sidecars' elevation_m in 730 rows (at most 1e-6 m); the KITTI hash and the
synthetic world's figures are unchanged; all four conversions of the check (scene-0523 with and without the map,
scene-0916, a KITTI drive) gave the same bytes under all seven kernels."""

from __future__ import annotations

import hashlib
from pathlib import Path

from kitti_fixtures import make_raw_tree

from simradar.cli.main import main as simradar_main

KITTI_SHA1 = "25520b300216a0fd5e3b7cf2f33d0f75639a22a0"
#: simradar nuscenes on the real scene-0523 (its own LiDAR): like the KITTI conversion (whose hash matched on an Intel
#: Xeon and an AMD EPYC) a numpy / scipy computation from fixed input; recorded on the AMD EPYC, unchanged there with
#: numpy's vectorised paths switched off (NPY_DISABLE_CPU_FEATURES up to AVX2 / FMA3 / AVX-512) and, since 2026-12-25,
#: under each of OpenBLAS's seven x86-64 kernel types (OPENBLAS_CORETYPE).
NUSCENES_0523_SHA1 = "c864e2bac481a1136c7c8a65afb4cd45656fcff3"
#: The synthetic world's mesh radar is ray cast (open3d / Embree), whose last bits differ between CPUs: no hash is
#: pinned across machines, only figures that a real change of the radar model moves (recorded 2026-12-21; the
#: tolerances are far above last-bit differences of a ray hit): sweeps, points, mean range (m), mean RCS (dBsm),
#: share of dyn_prop 0 (moving), mean |vx_comp| (m/s).
SYNTH_RADAR_FIGURES = {"sweeps": 39, "points": 4854, "range_m": 27.0846, "rcs_dbsm": -19.0641, "moving": 0.15122,
                       "abs_vx_comp_mps": 2.19210}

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


def test_nuscenes_conversion_bytes(real_data, tmp_path):
    out = tmp_path / "sim"
    assert simradar_main(["nuscenes", str(real_data / "nuscenes-scene-0523"), "--version", "v1.0-mini", "--out",
                          str(out), "--seed", "5"]) == 0
    assert _tree_sha1(out, ("samples/RADAR_FRONT_SIM*/*", "sweeps/RADAR_FRONT_SIM*/*")) == NUSCENES_0523_SHA1


def test_synthetic_world_radar_is_the_same_bytes_on_a_machine_and_the_same_figures_on_every_cpu(synth_root, tmp_path):
    from simradar.synth.dataset import synthesize

    patterns = ("samples/RADAR_FRONT/*.pcd", "sweeps/RADAR_FRONT/*.pcd")
    synthesize(tmp_path, "nuscenes", 1, 3.0, 0, "tiny", ("clear",))  # synth_root's world, again
    assert _tree_sha1(tmp_path / "nuscenes", patterns) == _tree_sha1(synth_root, patterns)
    mismatches = figures_mismatch(synth_radar_figures(synth_root), SYNTH_RADAR_FIGURES)
    assert not mismatches, mismatches


def synth_radar_figures(root: Path, recs=None) -> dict:
    """The figures of a synthetic nuScenes dataroot's RADAR_FRONT sweeps (or of the given records) that
    ``SYNTH_RADAR_FIGURES`` pins."""
    import numpy as np

    from simradar.io.pcd import read_radar_pcd

    files = sorted({p for pat in ("samples/RADAR_FRONT/*.pcd", "sweeps/RADAR_FRONT/*.pcd") for p in root.glob(pat)})
    if recs is None:
        recs = np.concatenate([read_radar_pcd(p) for p in files])
    return {"sweeps": len(files), "points": len(recs), "range_m": float(np.hypot(recs["x"], recs["y"]).mean()),
            "rcs_dbsm": float(recs["rcs"].mean()), "moving": float((recs["dyn_prop"] == 0).mean()),
            "abs_vx_comp_mps": float(np.abs(recs["vx_comp"]).mean())}


#: How far each figure may move between CPUs: far above a ray hit's last-bit difference (a few detections at a
#: threshold may flip, each moving the mean range by about 1 cm), below what a real change of the radar model moves.
FIGURE_TOLERANCES = {"sweeps": 0, "points": 5, "range_m": 0.05, "rcs_dbsm": 0.05, "moving": 0.005,
                     "abs_vx_comp_mps": 0.01}


def figures_mismatch(got: dict, want: dict) -> list[str]:
    """The figures of ``got`` outside ``FIGURE_TOLERANCES`` of ``want``, as readable lines (empty: they agree)."""
    return [f"{k}: {got[k]} vs {want[k]} (tolerance {tol})" for k, tol in FIGURE_TOLERANCES.items()
            if abs(got[k] - want[k]) > tol]
