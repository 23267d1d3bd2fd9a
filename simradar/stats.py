"""Compare two sets of nuScenes radar sweeps (e.g. real RADAR_FRONT against simulated).

Pure numbers first (numpy / scipy): loading a set of PCDs, per-set figures, 1-D distribution
distances, a text table and a PNG of histograms. The optional nuScenes part (`nuscenes_supports`)
imports the devkit lazily and measures, per radar point, whether a LiDAR point or an annotated box
backs it (SPEC.md section 2 quotes these figures for the real sensor).

Frames: radar points are in the radar frame (x forward, y left, z up, metres; z is 0 for the
ARS 408). Range is the bird's-eye distance sqrt(x^2 + y^2) in metres, azimuth atan2(y, x) in
degrees (positive to the left), RCS in dBsm, velocities in m/s. Transforms are 4x4 T_a_from_b.
"""

from __future__ import annotations

import io
import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import ks_2samp, wasserstein_distance

from simradar.errors import UserError
from simradar.geometry import apply_transform, invert_transform
from simradar.io.nuscenes import T_from_pose_record, open_nuscenes, read_lidar_top
from simradar.io.pcd import RADAR_DTYPE, default_filter_mask, read_radar_pcd

# Figures of the LiDAR / box support test (SPEC.md section 2).
LIDAR_SUPPORT_RADIUS_M = 1.0
LIDAR_SUPPORT_MIN_HEIGHT_M = 0.3  # ego-frame z; ego z = 0 is the ground plane in nuScenes
LIDAR_SUPPORT_MAX_HEIGHT_M = 3.0
BOX_MARGIN_M = 1.0  # added to the box length and to its width (0.5 m on each side)

# Quantities compared by `distribution_distances` and plotted by `plot_comparison`.
DISTANCE_QUANTITIES: tuple[str, ...] = ("range_m", "azimuth_deg", "rcs_dbsm", "points_per_sweep",
                                        "v_comp_abs_mps")


@dataclass(frozen=True)
class RadarSet:
    """A set of radar sweeps.

    raw_sweeps: every record of each file; sweeps: the records the figures use (after the devkit's
    default filters unless `filtered` is False); raw_counts / filtered_counts: points per sweep
    before and after the default filters (both kept whatever `filtered` says).
    """

    name: str
    files: tuple[Path, ...]
    raw_sweeps: tuple[np.ndarray, ...]
    sweeps: tuple[np.ndarray, ...]
    raw_counts: tuple[int, ...]
    filtered_counts: tuple[int, ...]
    filtered: bool = True

    def __len__(self) -> int:
        return len(self.sweeps)

    def points(self) -> np.ndarray:
        """All used records of the set, concatenated (RADAR_DTYPE)."""
        if not self.sweeps:
            return np.zeros(0, dtype=RADAR_DTYPE)
        return np.concatenate(self.sweeps)


@dataclass(frozen=True)
class PointSupport:
    """Per-point evidence for one sweep, aligned with RadarSet.sweeps[i]."""

    lidar_support: np.ndarray  # (N,) bool: a LiDAR point 0.3-3 m high within 1 m in BEV
    in_box: np.ndarray  # (N,) bool: inside an annotated box enlarged by BOX_MARGIN_M (BEV)


def radar_set_from_records(name: str, raw_sweeps: Sequence[np.ndarray],
                           files: Sequence[os.PathLike | str] | None = None,
                           apply_filters: bool = True) -> RadarSet:
    """Build a RadarSet from in-memory RADAR_DTYPE sweeps (one array per sweep)."""
    raw = tuple(np.asarray(s) for s in raw_sweeps)
    for s in raw:
        if s.dtype != RADAR_DTYPE:
            raise ValueError(f"sweeps must have RADAR_DTYPE, got {s.dtype}")
    masks = [default_filter_mask(s) for s in raw]
    used = tuple(s[m] for s, m in zip(raw, masks, strict=True)) if apply_filters else raw
    file_paths = tuple(Path(f) for f in files) if files is not None else tuple(Path(f"sweep_{i:06d}.pcd")
                                                                               for i in range(len(raw)))
    if len(file_paths) != len(raw):
        raise ValueError("files and raw_sweeps differ in length")
    return RadarSet(name=name, files=file_paths, raw_sweeps=raw, sweeps=used,
                    raw_counts=tuple(len(s) for s in raw),
                    filtered_counts=tuple(int(m.sum()) for m in masks), filtered=apply_filters)


def list_radar_files(path: os.PathLike | str) -> list[Path]:
    """The *.pcd files of a folder (sorted by name, not recursive), or a single .pcd file."""
    p = Path(path)
    if p.is_file():
        if p.suffix.lower() != ".pcd":
            raise UserError("not a radar .pcd file", p)
        return [p]
    if not p.is_dir():
        raise UserError("radar folder or .pcd file not found", p)
    files = sorted(f for f in p.iterdir() if f.suffix.lower() == ".pcd" and f.is_file())
    if not files:
        raise UserError("folder holds no .pcd files", p)
    return files


def load_radar_set(path: os.PathLike | str, name: str | None = None, apply_filters: bool = True) -> RadarSet:
    """Load a folder of radar PCDs (or one .pcd) as a RadarSet.

    name defaults to the folder's name (for a single file, the file's folder). The devkit's default
    filters (invalid_state 0, dyn_prop 0-6, ambig_state 3) are applied unless apply_filters is False.
    """
    p = Path(path)
    files = list_radar_files(p)
    if name is None:
        folder = p if p.is_dir() else p.parent
        name = folder.resolve().name or str(folder)
    return radar_set_from_records(name, [read_radar_pcd(f) for f in files], files, apply_filters)


# ----------------------------------------------------------------------------------------- figures

def point_range_m(records: np.ndarray) -> np.ndarray:
    """Bird's-eye range sqrt(x^2 + y^2) in metres (radar frame)."""
    return np.hypot(records["x"].astype(np.float64), records["y"].astype(np.float64))


def point_azimuth_deg(records: np.ndarray) -> np.ndarray:
    """Azimuth atan2(y, x) in degrees (radar frame, positive to the left)."""
    return np.degrees(np.arctan2(records["y"].astype(np.float64), records["x"].astype(np.float64)))


def point_v_comp_abs_mps(records: np.ndarray) -> np.ndarray:
    """|v_comp| = hypot(vx_comp, vy_comp) in m/s (ego-motion compensated velocity)."""
    return np.hypot(records["vx_comp"].astype(np.float64), records["vy_comp"].astype(np.float64))


def quantity_samples(radar_set: RadarSet) -> dict[str, np.ndarray]:
    """The 1-D samples behind DISTANCE_QUANTITIES: per point, except points_per_sweep (per sweep)."""
    pts = radar_set.points()
    return {
        "range_m": point_range_m(pts),
        "azimuth_deg": point_azimuth_deg(pts),
        "rcs_dbsm": pts["rcs"].astype(np.float64),
        "points_per_sweep": np.array([len(s) for s in radar_set.sweeps], dtype=np.float64),
        "v_comp_abs_mps": point_v_comp_abs_mps(pts),
    }


def _percentiles(values: np.ndarray, qs: Sequence[float]) -> list[float]:
    if len(values) == 0:
        return [math.nan] * len(qs)
    return [float(v) for v in np.percentile(values, qs)]


def _mean_min_max(values: Sequence[int]) -> tuple[float, float, float]:
    if len(values) == 0:
        return math.nan, math.nan, math.nan
    a = np.asarray(values, dtype=np.float64)
    return float(a.mean()), float(a.min()), float(a.max())


def sweep_figures(radar_set: RadarSet, support: Sequence[PointSupport] | None = None) -> dict[str, float]:
    """Summary figures of a radar set (flat dict, name -> float; units in the names).

    Points per sweep raw and after the default filters (mean/min/max); over the used points:
    range p10/p50/p90/max, azimuth p5/p95, RCS p10/p50/p90 (numpy's linear percentiles); dyn_prop
    counts and shares 0..7; share with pdh0 >= 5 (false-alarm probability >= 99 %). With `support`
    (one PointSupport per sweep) also lidar_support_share and in_box_share.
    """
    fig: dict[str, float] = {"sweeps": float(len(radar_set.sweeps))}
    for label, counts in (("raw", radar_set.raw_counts), ("filtered", radar_set.filtered_counts)):
        mean, lo, hi = _mean_min_max(counts)
        fig[f"points_{label}_mean"] = mean
        fig[f"points_{label}_min"] = lo
        fig[f"points_{label}_max"] = hi
        fig[f"points_{label}_std"] = float(np.std(counts)) if len(counts) else math.nan
    pts = radar_set.points()
    n = len(pts)
    fig["points_used_total"] = float(n)
    rng = point_range_m(pts)
    for q, v in zip((10, 50, 90), _percentiles(rng, (10, 50, 90)), strict=True):
        fig[f"range_p{q}_m"] = v
    fig["range_max_m"] = float(rng.max()) if n else math.nan
    az = point_azimuth_deg(pts)
    for q, v in zip((5, 95), _percentiles(az, (5, 95)), strict=True):
        fig[f"azimuth_p{q}_deg"] = v
    for q, v in zip((10, 50, 90), _percentiles(pts["rcs"].astype(np.float64), (10, 50, 90)), strict=True):
        fig[f"rcs_p{q}_dbsm"] = v
    dyn = np.bincount(np.clip(pts["dyn_prop"].astype(np.int64), 0, 7), minlength=8) if n else np.zeros(8)
    for k in range(8):
        fig[f"dyn_prop_{k}_count"] = float(dyn[k])
    for k in range(8):
        fig[f"dyn_prop_{k}_share"] = float(dyn[k] / n) if n else math.nan
    fig["pdh0_ge5_share"] = float(np.mean(pts["pdh0"] >= 5)) if n else math.nan
    if support is not None:
        if len(support) != len(radar_set.sweeps):
            raise ValueError(f"support has {len(support)} sweeps, the set {len(radar_set.sweeps)}")
        for s, sw in zip(support, radar_set.sweeps, strict=True):
            if len(s.lidar_support) != len(sw) or len(s.in_box) != len(sw):
                raise ValueError("support arrays must align with the set's used points")
        lid = np.concatenate([s.lidar_support for s in support]) if support else np.zeros(0, bool)
        box = np.concatenate([s.in_box for s in support]) if support else np.zeros(0, bool)
        fig["lidar_support_share"] = float(lid.mean()) if len(lid) else math.nan
        fig["in_box_share"] = float(box.mean()) if len(box) else math.nan
    return fig


def distribution_distances(a: RadarSet, b: RadarSet) -> dict[str, dict[str, float]]:
    """1-D Wasserstein distance (in the quantity's unit) and two-sample KS statistic per quantity.

    Quantities: range_m, azimuth_deg, rcs_dbsm, points_per_sweep, v_comp_abs_mps. NaN where a side
    has no samples.
    """
    qa, qb = quantity_samples(a), quantity_samples(b)
    out: dict[str, dict[str, float]] = {}
    for key in DISTANCE_QUANTITIES:
        xa, xb = qa[key], qb[key]
        xa, xb = xa[np.isfinite(xa)], xb[np.isfinite(xb)]
        if len(xa) == 0 or len(xb) == 0:
            out[key] = {"wasserstein": math.nan, "ks": math.nan, "ks_pvalue": math.nan}
            continue
        with warnings.catch_warnings():  # tiny samples: the p-value falls back to asymp; stat is exact
            warnings.simplefilter("ignore", RuntimeWarning)
            ks = ks_2samp(xa, xb)
        out[key] = {"wasserstein": float(wasserstein_distance(xa, xb)), "ks": float(ks.statistic),
                    "ks_pvalue": float(ks.pvalue)}
    return out


#: Categorical fields compared by total variation: (field, on which records) - the used points, or every record of
#: the file (the validity fields, which the default filters would otherwise pin to one value).
FIELD_QUANTITIES: tuple[tuple[str, str], ...] = (("dyn_prop", "used"), ("pdh0", "used"), ("invalid_state", "raw"),
                                                 ("ambig_state", "raw"))


def total_variation(a: np.ndarray, b: np.ndarray) -> float:
    """Total variation distance, 0.5 sum |p_a - p_b|, between the value distributions of two integer samples (NaN
    when a side is empty)."""
    if len(a) == 0 or len(b) == 0:
        return math.nan
    values = np.union1d(a, b)
    pa = np.array([(a == v).mean() for v in values])
    pb = np.array([(b == v).mean() for v in values])
    return float(0.5 * np.abs(pa - pb).sum())


def field_distances(a: RadarSet, b: RadarSet) -> dict[str, float]:
    """``{field: total variation}`` of :data:`FIELD_QUANTITIES` (``<field>_raw`` for those on every record)."""
    def records(s: RadarSet, which: str) -> np.ndarray:
        if which == "used":
            return s.points()
        return np.concatenate(s.raw_sweeps) if s.raw_sweeps else np.zeros(0, dtype=RADAR_DTYPE)

    return {key if which == "used" else f"{key}_raw": total_variation(records(a, which)[key].astype(np.int64),
                                                                      records(b, which)[key].astype(np.int64))
            for key, which in FIELD_QUANTITIES}


#: The fidelity tolerances of the issue "simradar fidelity, second generation" (simulated B against real A):
#: (check, kind, figure or distance, tolerance). kind: "rel" |B/A - 1| <= tol, "ratio" B/A >= tol, "abs"
#: |B - A| <= tol, "dist" distance <= tol.
FIDELITY_CHECKS: tuple[tuple[str, str, str, float], ...] = (
    ("points per sweep (filtered) within 25 %", "rel", "points_filtered_mean", 0.25),
    ("its sweep-to-sweep std >= 0.5x real", "ratio", "points_filtered_std", 0.5),
    ("points per sweep (raw) within 25 %", "rel", "points_raw_mean", 0.25),
    ("dyn_prop total variation <= 0.10", "dist", "tv:dyn_prop", 0.10),
    ("pdh0 total variation <= 0.10", "dist", "tv:pdh0", 0.10),
    ("invalid_state total variation <= 0.10", "dist", "tv:invalid_state_raw", 0.10),
    ("ambig_state total variation <= 0.10", "dist", "tv:ambig_state_raw", 0.10),
    ("in-box share within 0.08", "abs", "in_box_share", 0.08),
    ("LiDAR support share within 0.08", "abs", "lidar_support_share", 0.08),
    ("range KS <= 0.15", "dist", "ks:range_m", 0.15),
    ("azimuth KS <= 0.15", "dist", "ks:azimuth_deg", 0.15),
    ("RCS KS <= 0.25", "dist", "ks:rcs_dbsm", 0.25),
)


def fidelity_checks(fig_a: dict[str, float], fig_b: dict[str, float], dist: dict[str, dict[str, float]],
                    fields: dict[str, float]) -> list[dict]:
    """Each of :data:`FIDELITY_CHECKS` as ``{check, real, sim, value, tolerance, passed}`` (A is the real set);
    ``passed`` is None where a figure is missing (e.g. the support shares without ``--nuscenes``)."""
    out = []
    for name, kind, key, tol in FIDELITY_CHECKS:
        a = b = math.nan
        if kind == "dist":
            what, k = key.split(":")
            value = fields.get(k, math.nan) if what == "tv" else dist.get(k, {}).get("ks", math.nan)
        else:
            a, b = fig_a.get(key, math.nan), fig_b.get(key, math.nan)
            value = {"rel": abs(b / a - 1.0) if a else math.nan, "ratio": b / a if a else math.nan,
                     "abs": abs(b - a)}[kind]
        passed = None if not math.isfinite(value) else bool(value >= tol if kind == "ratio" else value <= tol)
        out.append({"check": name, "real": a, "sim": b, "value": value, "tolerance": tol, "passed": passed})
    return out


def format_checks(checks: list[dict]) -> str:
    rows = [("check", "value", "verdict")]
    rows += [(c["check"], _fmt(c["value"]), {True: "pass", False: "FAIL", None: "n/a"}[c["passed"]]) for c in checks]
    w = [max(len(r[i]) for r in rows) for i in range(3)]
    lines = ["  ".join((r[0].ljust(w[0]), r[1].rjust(w[1]), r[2])) for r in rows]
    lines.insert(1, "  ".join("-" * x for x in w))
    n_fail = sum(c["passed"] is False for c in checks)
    return "\n".join(lines) + f"\n{len(checks) - n_fail} of {len(checks)} checks pass or n/a, {n_fail} fail\n"


# ------------------------------------------------------------------------------------------ output

def _fmt(v: float | None) -> str:
    if v is None:
        return "-"
    if isinstance(v, float) and math.isnan(v):
        return "nan"
    if float(v).is_integer() and abs(v) < 1e9:
        return f"{int(v)}"
    return f"{v:.3f}"


def _aligned_block(rows: Sequence[Sequence[str]]) -> list[str]:
    """Header, rule and rows of a plain-text table: the first column left-aligned, the others right-aligned."""
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]

    def line(r: Sequence[str]) -> str:
        return "  ".join([r[0].ljust(widths[0])] + [c.rjust(w) for c, w in zip(r[1:], widths[1:], strict=True)])

    return [line(rows[0]), "  ".join("-" * w for w in widths)] + [line(r) for r in rows[1:]]


def format_table(fig_a: dict[str, float], fig_b: dict[str, float], dist: dict[str, dict[str, float]],
                 names: Sequence[str], fields: dict[str, float] | None = None) -> str:
    """Plain-text aligned table: one row per figure with columns A, B, B-A, then the distances (and the fields'
    total variations of :func:`field_distances` when given)."""
    name_a, name_b = names
    keys = list(fig_a) + [k for k in fig_b if k not in fig_a]
    rows: list[tuple[str, ...]] = [("figure", str(name_a), str(name_b), "B-A")]
    for k in keys:
        va, vb = fig_a.get(k), fig_b.get(k)
        diff = vb - va if va is not None and vb is not None else None
        rows.append((k, _fmt(va), _fmt(vb), _fmt(diff)))
    out = _aligned_block(rows)
    drows: list[tuple[str, ...]] = [("distance (A vs B)", "wasserstein", "ks")]
    drows += [(k, _fmt(d.get("wasserstein")), _fmt(d.get("ks"))) for k, d in dist.items()]
    out += ["", *_aligned_block(drows)]
    if fields:
        frows = [("field (A vs B)", "total variation"), *((k, _fmt(v)) for k, v in fields.items())]
        out += ["", *_aligned_block(frows)]
    return "\n".join(out) + "\n"


def format_figures(fig: dict[str, float], name: str) -> str:
    """Plain-text aligned table of one set's figures (``simradar stats A`` with no B)."""
    return "\n".join(_aligned_block([("figure", str(name)), *((k, _fmt(v)) for k, v in fig.items())])) + "\n"


def plot_comparison(a: RadarSet, b: RadarSet, names: Sequence[str]) -> bytes:
    """PNG bytes: 2x3 panels (range, azimuth, RCS, points per sweep, |v_comp| histograms as
    densities on shared bins, and a bird's-eye scatter of all used points in the radar frame)."""
    return plot_sets([a, b], names)


def plot_sets(sets: Sequence[RadarSet], names: Sequence[str]) -> bytes:
    """:func:`plot_comparison` for one or two sets (one: its own histograms and bird's-eye view)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    colors = ("tab:blue", "tab:orange")
    qs = [quantity_samples(x) for x in sets]
    titles = {"range_m": "range (m)", "azimuth_deg": "azimuth (deg)", "rcs_dbsm": "RCS (dBsm)",
              "points_per_sweep": "points per sweep", "v_comp_abs_mps": "|v_comp| (m/s)"}
    fig = Figure(figsize=(15, 9), dpi=80)
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 3)
    for ax, key in zip(axes.flat, DISTANCE_QUANTITIES, strict=False):
        xs = [q[key][np.isfinite(q[key])] for q in qs]
        both = np.concatenate(xs)
        if len(both):
            lo, hi = float(both.min()), float(both.max())
            if hi <= lo:
                lo, hi = lo - 0.5, hi + 0.5
            bins = np.linspace(lo, hi, 41)
            for x, label, color in zip(xs, names, colors, strict=False):
                if len(x):
                    ax.hist(x, bins=bins, density=True, histtype="step", linewidth=1.5, color=color,
                            label=f"{label} (n={len(x)})")
            ax.legend(fontsize=8)
        ax.set_title(titles[key])
        ax.set_xlabel(titles[key])
        ax.set_ylabel("density (share per unit)")
    ax = axes.flat[5]
    for x, label, color in zip(sets, names, colors, strict=False):
        pts = x.points()
        ax.scatter(pts["y"], pts["x"], s=2, alpha=0.4, color=color, label=label)
    ax.invert_xaxis()  # y points left: draw left on the left
    ax.set_xlabel("y left (m, radar frame)")
    ax.set_ylabel("x forward (m, radar frame)")
    ax.set_title("bird's-eye view")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8, markerscale=4)
    flt = {True: "the devkit's default filters applied", False: "no filter (every point)"}
    fig.suptitle(" vs ".join(f"{n} ({len(x.raw_counts)} sweeps, {flt[x.filtered]})" for x, n in zip(
        sets, names, strict=False)), fontsize=11)
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


# ------------------------------------------------------------------------- support (pure geometry)

def lidar_support_mask(radar_xy_m: np.ndarray, lidar_xy_m: np.ndarray,
                       radius_m: float = LIDAR_SUPPORT_RADIUS_M) -> np.ndarray:
    """(N,) bool: a LiDAR point lies within radius_m of the radar point in bird's-eye view.

    Both inputs are (N,2) / (M,2) x, y in the same frame (metres).
    """
    radar_xy_m = np.asarray(radar_xy_m, np.float64).reshape(-1, 2)
    lidar_xy_m = np.asarray(lidar_xy_m, np.float64).reshape(-1, 2)
    if len(radar_xy_m) == 0 or len(lidar_xy_m) == 0:
        return np.zeros(len(radar_xy_m), dtype=bool)
    dist, _ = cKDTree(lidar_xy_m).query(radar_xy_m, k=1, distance_upper_bound=radius_m)
    return np.isfinite(dist) & (dist <= radius_m)


def points_in_boxes_bev(points_xy_m: np.ndarray, centers_xy_m: np.ndarray, lengths_m: np.ndarray,
                        widths_m: np.ndarray, yaws_rad: np.ndarray,
                        margin_m: float = BOX_MARGIN_M) -> np.ndarray:
    """(N,) bool: the point lies inside at least one oriented BEV rectangle.

    Boxes (K of them) are centre (x, y), length along the heading yaw (rad, from the frame's x axis
    towards y), width across it, all in the points' frame; each is enlarged by margin_m in length and
    in width (margin_m / 2 on each side).
    """
    p = np.asarray(points_xy_m, np.float64).reshape(-1, 2)
    c = np.asarray(centers_xy_m, np.float64).reshape(-1, 2)
    if len(p) == 0 or len(c) == 0:
        return np.zeros(len(p), dtype=bool)
    yaw = np.asarray(yaws_rad, np.float64).reshape(-1)
    half_l = (np.asarray(lengths_m, np.float64).reshape(-1) + margin_m) / 2
    half_w = (np.asarray(widths_m, np.float64).reshape(-1) + margin_m) / 2
    d = p[:, None, :] - c[None, :, :]  # (N, K, 2)
    cos, sin = np.cos(yaw)[None, :], np.sin(yaw)[None, :]
    along = d[..., 0] * cos + d[..., 1] * sin
    across = -d[..., 0] * sin + d[..., 1] * cos
    return np.any((np.abs(along) <= half_l[None, :]) & (np.abs(across) <= half_w[None, :]), axis=1)


def lidar_points_in_radar_frame(lidar_xyz_sensor: np.ndarray, T_ego_from_lidar: np.ndarray,
                                T_global_from_lidar_ego: np.ndarray, T_global_from_radar_ego: np.ndarray,
                                T_ego_from_radar: np.ndarray,
                                min_height_m: float = LIDAR_SUPPORT_MIN_HEIGHT_M,
                                max_height_m: float = LIDAR_SUPPORT_MAX_HEIGHT_M) -> np.ndarray:
    """LiDAR points (lidar sensor frame) kept by height, returned (M,3) in the radar frame.

    Height is the z of the point in the LiDAR record's ego frame (z = 0 on the ground); the chain is
    lidar -> lidar ego -> global -> radar ego -> radar, each ego frame at its own record's pose.
    """
    p_ego = apply_transform(T_ego_from_lidar, np.asarray(lidar_xyz_sensor, np.float64).reshape(-1, 3))
    keep = (p_ego[:, 2] >= min_height_m) & (p_ego[:, 2] <= max_height_m)
    T_radar_from_lidar_ego = (invert_transform(T_ego_from_radar) @ invert_transform(T_global_from_radar_ego)
                              @ T_global_from_lidar_ego)
    return apply_transform(T_radar_from_lidar_ego, p_ego[keep])


# ---------------------------------------------------------------------- support (nuScenes devkit)

def _match_sample_data(nusc, files: Sequence[Path]) -> list[tuple[dict, dict]]:
    """Per file (pose_sd, radar_cs, lidar_sd): the sample_data record whose ego pose places the radar
    (and whose token gives the boxes), the RADAR_FRONT calibrated_sensor record, and the LIDAR_TOP
    sample_data record whose sweep gives the LiDAR support."""
    by_radar_name: dict[str, dict] = {}
    by_lidar_name: dict[str, dict] = {}
    for sd in nusc.sample_data:
        base = sd["filename"].rsplit("/", 1)[-1]
        if sd["channel"] == "RADAR_FRONT":
            by_radar_name[base] = sd
        elif sd["channel"] == "LIDAR_TOP" and base.endswith(".pcd.bin"):
            by_lidar_name[base[: -len(".pcd.bin")] + ".pcd"] = sd
    out = []
    for f in files:
        if f.name in by_radar_name:  # a real sweep: its own pose and calibration
            sd = by_radar_name[f.name]
            sample = nusc.get("sample", sd["sample_token"])
            lidar_sd = nusc.get("sample_data", sample["data"]["LIDAR_TOP"])
            radar_cs = nusc.get("calibrated_sensor", sd["calibrated_sensor_token"])
            out.append((sd, radar_cs, lidar_sd))
        elif f.name in by_lidar_name:  # a simulated sweep: RADAR_FRONT mounting at the LiDAR's pose
            lidar_sd = by_lidar_name[f.name]
            sample = nusc.get("sample", lidar_sd["sample_token"])
            if "RADAR_FRONT" not in sample["data"]:
                raise UserError("its sample has no RADAR_FRONT calibration to place the radar", f)
            radar_sd = nusc.get("sample_data", sample["data"]["RADAR_FRONT"])
            radar_cs = nusc.get("calibrated_sensor", radar_sd["calibrated_sensor_token"])
            out.append((lidar_sd, radar_cs, lidar_sd))
        else:
            raise UserError("matches no RADAR_FRONT or LIDAR_TOP sample_data file name in the dataroot", f)
    return out


def nuscenes_supports(radar_set: RadarSet, dataroot: os.PathLike | str, version: str = "v1.0-mini",
                      nusc=None) -> list[PointSupport]:
    """Per sweep of the set, the LiDAR support and in-box flags of its used points.

    A real file matches a RADAR_FRONT sample_data by file name: radar frame = that record's
    calibrated sensor at that record's ego pose. A simulated file `<LIDAR_TOP name minus .pcd.bin>.pcd`
    uses the sample's RADAR_FRONT calibrated sensor at the LIDAR_TOP record's ego pose. The LiDAR
    sweep is the sample's LIDAR_TOP (for simulated files, the matched record itself); boxes come from
    nusc.get_boxes of the record that gives the pose. `nusc` may be passed to reuse a loaded NuScenes.
    """
    if nusc is None:
        nusc = open_nuscenes(dataroot, version)
    supports = []
    for (pose_sd, radar_cs, lidar_sd), sweep in zip(_match_sample_data(nusc, radar_set.files),
                                                    radar_set.sweeps, strict=True):
        T_ego_from_radar = T_from_pose_record(radar_cs)
        T_global_from_radar_ego = T_from_pose_record(nusc.get("ego_pose", pose_sd["ego_pose_token"]))
        T_radar_from_global = invert_transform(T_global_from_radar_ego @ T_ego_from_radar)
        radar_xy = np.stack([sweep["x"], sweep["y"]], axis=1).astype(np.float64)

        lidar_xyz = read_lidar_top(Path(nusc.dataroot) / lidar_sd["filename"])[:, :3]
        lidar_radar = lidar_points_in_radar_frame(
            lidar_xyz,
            T_from_pose_record(nusc.get("calibrated_sensor", lidar_sd["calibrated_sensor_token"])),
            T_from_pose_record(nusc.get("ego_pose", lidar_sd["ego_pose_token"])),
            T_global_from_radar_ego, T_ego_from_radar)
        lidar_ok = lidar_support_mask(radar_xy, lidar_radar[:, :2])

        boxes = nusc.get_boxes(pose_sd["token"])
        if boxes:
            centers = apply_transform(T_radar_from_global, np.array([bx.center for bx in boxes]))
            heading_global = np.array([bx.rotation_matrix[:, 0] for bx in boxes])  # box x axis = length
            heading_radar = heading_global @ T_radar_from_global[:3, :3].T
            yaws = np.arctan2(heading_radar[:, 1], heading_radar[:, 0])
            wlh = np.array([bx.wlh for bx in boxes])
            in_box = points_in_boxes_bev(radar_xy, centers[:, :2], wlh[:, 1], wlh[:, 0], yaws)
        else:
            in_box = np.zeros(len(sweep), dtype=bool)
        supports.append(PointSupport(lidar_support=lidar_ok, in_box=in_box))
    return supports
