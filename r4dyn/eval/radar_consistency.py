"""Is the radar loss zero at the true depth? The radar depth of each supervised pixel against the true depth.

R4Dyn's depth-gradient target (paper eq. 4) is ``D = D_hat + Delta_j`` with ``Delta_j = d_radar(r_j) - D_hat(r_j)``:
a supervised pixel p (binary map W = 1) is pulled until the prediction at its associated radar pixel r_j equals the
radar depth d_j. That is the true depth only when r_j shows the surface the radar hit. This module measures how often
it does, on the same maps the training uses (:class:`r4dyn.data.NuScenesDepth`'s supervision: accumulation of the
sweeps t-3..t+3, projection, clutter removal and object focus, duplication to fixed box rows, bilateral association).

Frames and units: pixels are (column, row) on the network grid ``size_wh`` with pixel centres at integer
coordinates (the :mod:`r4dyn.geometry` convention, the LiDAR ground truth's); depths are camera z in metres; points
``*_cam_m`` are in the CAM_FRONT frame of the target image, ``*_global_m`` in the nuScenes global frame.

Truth at r_j, two sources:
- ``dense``: the synthetic world's ray-cast depth and instance maps (``gt/CAM_FRONT/{depth,instance}/<stem>.png``,
  written by ``simradar synth`` at the camera's native size), read along the ray through the centre of r_j (the
  native pixel whose ray is nearest to it).
- ``lidar``: the projected LIDAR_TOP sweep (:func:`r4dyn.eval.groundtruth.lidar_ground_truth`) at r_j, or at the
  nearest LiDAR pixel within one pixel of it (8-neighbourhood; nearest by offset, ties in row-major order). This is
  the only truth of real nuScenes data; on the synthetic world it makes the two comparable.

Causes of a radar depth nearer than the truth at r_j (:func:`causes`), from the annotated 3-D boxes (the devkit's
``points_in_box``): whether r_j is a copy at a fixed box row (the paper's duplication) or the point's own pixel;
whether the surface at r_j (back-projected from the truth) lies in the supervising box, in another annotated box,
or in neither (the static world: road, kerb, building behind the object); whether the radar point lies in its
box's footprint (bird's-eye view, since the radar collapses elevation) or outside it (a ground, clutter or other
object return kept as the box's nearest by the clutter rule, or smear of the accumulation).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass

import numpy as np

from r4dyn import radar as R
from r4dyn.eval.groundtruth import lidar_ground_truth
from r4dyn.eval.photometric_check import synth_gt_paths
from simradar.geometry import apply_transform, invert_transform, pixel_index
from simradar.io.nuscenes import T_global_from_sensor

__all__ = ["RATIO_BINS", "SupervisionTrace", "Truth", "box_motion", "causes", "consistency_rows", "dense_truth",
           "key_frames", "lidar_truth", "measure", "trace_supervision",
           "truth_near"]

#: The ratio bins of the table: d_j / truth within 10 %, below 0.8 (nearer), above 1.25 (farther).
RATIO_BINS = (("within 10 %", 0.9, 1.1), ("< 0.8", 0.0, 0.8), ("> 1.25", 1.25, np.inf))
#: Box footprint growth for the radar point test (bird's-eye view): 10 % on length and width, as a margin for
#: the radar's range and azimuth noise.
FOOTPRINT_FACTOR = 1.1
#: A vehicle moves when its annotation speed is above this (m/s).
MOVING_MPS = 0.5


@dataclass(frozen=True)
class SupervisionTrace:
    """The W = 1 pixels of one target image and where their radar depth comes from (N pixels, M boxes).

    pixel, source: (N,2) int64 (column, row) of p and of its associated radar pixel r_j (network grid).
    radar_depth_m: (N,) float64 d_j, camera z of the radar point (metres).
    copy: (N,) bool, r_j is a duplicate of the point at a fixed row of its box, not the point's own pixel.
    point_cam_m: (N,3) float64 the (accumulated, Doppler-compensated) radar point in the camera frame.
    box: (N,) int64 index of the supervising box in ``annotations``.
    annotations: (M,) sample_annotation tokens of the projected supervision boxes (their order in the maps).
    motion: (M,) the boxes' motion (:func:`box_motion`).
    T_global_from_cam: (4,4) the camera pose; K_network: (3,3) float64 the network-grid intrinsics (pixel centres at
    integers).
    """

    cam_token: str
    size_wh: tuple[int, int]
    pixel: np.ndarray
    source: np.ndarray
    radar_depth_m: np.ndarray
    copy: np.ndarray
    point_cam_m: np.ndarray
    box: np.ndarray
    annotations: tuple[str, ...]
    motion: tuple[str, ...]
    T_global_from_cam: np.ndarray
    K_network: np.ndarray
    mask: np.ndarray  # (H,W) bool, the binary map W (equal to the dataset item's radar_mask)

    def __len__(self) -> int:
        return int(self.radar_depth_m.shape[0])


def box_motion(nusc, ann_token: str, forward_global: np.ndarray) -> str:
    """'parked', 'stopped', 'leading', 'oncoming' (vehicles) or 'pedestrian' / 'other' of one annotation.

    Parked and stopped are the annotation's attribute; a moving vehicle (attribute vehicle.moving, or speed above
    :data:`MOVING_MPS`) is 'leading' when its velocity points along the ego camera's forward axis
    (``forward_global``, unit vector in the global frame) and 'oncoming' otherwise."""
    ann = nusc.get("sample_annotation", ann_token)
    if not ann["category_name"].startswith("vehicle."):
        return "pedestrian" if ann["category_name"].startswith("human.pedestrian.") else "other"
    attrs = {nusc.get("attribute", t)["name"] for t in ann["attribute_tokens"]}
    v = np.asarray(nusc.box_velocity(ann_token), dtype=np.float64)
    speed = float(np.hypot(v[0], v[1])) if np.all(np.isfinite(v[:2])) else float("nan")
    if "vehicle.parked" in attrs and not speed > MOVING_MPS:
        return "parked"
    if "vehicle.stopped" in attrs and not speed > MOVING_MPS:
        return "stopped"
    if not speed > MOVING_MPS:
        return "parked" if "vehicle.moving" not in attrs else "stopped"
    return "leading" if float(v[:2] @ forward_global[:2]) > 0 else "oncoming"


def trace_supervision(ds, cam_token: str, offsets: tuple[int, ...] = R.SUPERVISION_SWEEP_OFFSETS) -> SupervisionTrace:
    """The radar supervision of one CAM_FRONT record as ``ds`` (a :class:`r4dyn.data.NuScenesDepth` with
    ``radar_supervision``, mode 'gradient' or 'binary', annotation boxes) prepares it, with every supervised pixel
    traced to its radar point. The binary map equals the dataset item's ``radar_mask`` (tested). ``offsets``: the
    sweeps accumulated (the paper's t-3..t+3; ``(0,)`` for the reference sweep alone, a diagnostic)."""
    nusc = ds.nusc
    spec = ds.spec
    if spec.supervision_mode not in ("gradient", "binary") or ds.detector_boxes is not None:
        raise ValueError("trace_supervision follows the full method's maps (mode gradient/binary, annotation boxes)")
    w, h = ds.size_wh
    sd = nusc.get("sample_data", cam_token)
    image, orig_wh = ds._image(sd)
    K_network = ds.intrinsics(sd, orig_wh).double().numpy()
    T_global_from_cam = ds.camera_pose(cam_token)
    T_cam_from_global = invert_transform(T_global_from_cam)
    boxes, tokens = ds.annotation_boxes(cam_token, K_network)
    forward = T_global_from_cam[:3, 2] / max(np.linalg.norm(T_global_from_cam[:3, 2]), 1e-12)
    motion = tuple(box_motion(nusc, t, forward) for t in tokens)
    empty = SupervisionTrace(cam_token, (w, h), np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64), np.zeros(0),
                             np.zeros(0, bool), np.zeros((0, 3)), np.zeros(0, np.int64), tuple(tokens), motion,
                             T_global_from_cam, K_network, np.zeros((h, w), bool))
    ref = ds.radar_reference(cam_token, spec.radar_supervision_channel)
    if ref is None or not len(boxes):
        return empty
    sweeps = ds._sweeps(ref, offsets)
    if not sweeps:
        return empty
    T_cam_from_ref = T_cam_from_global @ T_global_from_sensor(nusc, ref)
    acc = R.accumulate_sweeps(sweeps)
    proj = R.project_radar(acc.points, T_cam_from_ref, K_network, (w, h))
    idx, box_index = R.filter_radar(proj.uv, proj.depth, boxes)
    uv_d, d_d, bi_d, src = R.duplicate_points(proj.uv[idx], proj.depth[idx], box_index, boxes)
    intensity = R.rgb_to_intensity(image.permute(1, 2, 0).numpy())
    maps = R.bilateral_association(uv_d, d_d, bi_d, boxes, intensity)
    rows, cols = np.nonzero(maps.mask)
    j = maps.assoc[rows, cols].astype(np.int64)
    points_ref = acc.points[proj.index[idx[src[j]]]]
    return SupervisionTrace(cam_token, (w, h), np.stack([cols, rows], axis=1).astype(np.int64),
                            maps.radar_pixel[j].astype(np.int64), maps.depth[j].astype(np.float64), j >= len(idx),
                            apply_transform(T_cam_from_ref, points_ref), bi_d[j].astype(np.int64), tuple(tokens),
                            motion, T_global_from_cam, K_network, maps.mask.copy())


@dataclass(frozen=True)
class Truth:
    """The true depth at some pixels: ``depth_m`` (N,) camera z in metres (NaN: no truth there), ``pixel`` (N,2) the
    pixel it was read at (for LiDAR the neighbour used), ``instance`` (N,) int64 the synthetic world's instance id
    there (0 the static world, -1 unknown)."""

    depth_m: np.ndarray
    pixel: np.ndarray
    instance: np.ndarray


def _native_index(coord: np.ndarray, scale: float, native: int) -> np.ndarray:
    """Native pixel index whose ray is nearest to the centre of network pixel ``coord``.

    A network pixel centre c (integer, centres-at-integers) sits at native coordinate x = (c + 0.5) / s - 0.5 (the
    half-pixel resize of :func:`r4dyn.geometry.resize_intrinsics`); the synthetic camera casts native pixel i
    through x = i (:mod:`simradar.synth.camera`, pixel centres at integers), so the nearest ray is floor(x + 0.5)."""
    x = (coord.astype(np.float64) + 0.5) / scale - 0.5
    return np.clip(pixel_index(x), 0, native - 1)


def dense_truth(nusc, cam_token: str, pixels: np.ndarray, size_wh: tuple[int, int]) -> Truth:
    """The synthetic world's ray-cast depth and instance at ``pixels`` (N,2) of the network grid ``size_wh``."""
    import cv2


    sd = nusc.get("sample_data", cam_token)
    depth_png, inst_png = synth_gt_paths(nusc.dataroot, sd["filename"])
    depth = cv2.imread(str(depth_png), cv2.IMREAD_UNCHANGED)
    inst = cv2.imread(str(inst_png), cv2.IMREAD_UNCHANGED)
    if depth is None or inst is None:
        raise FileNotFoundError(f"no dense ground truth {depth_png} for {sd['filename']} (a simradar synth world?)")
    H, W = depth.shape
    w, h = size_wh
    px = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    u = _native_index(px[:, 0], w / W, W)
    v = _native_index(px[:, 1], h / H, H)
    d = depth[v, u].astype(np.float64) / 256.0
    d[d <= 0] = np.nan  # sky or beyond the ray length
    return Truth(d, px, inst[v, u].astype(np.int64))


_NEIGHBOURS = np.array([(0, 0)] + sorted(((du, dv) for dv in (-1, 0, 1) for du in (-1, 0, 1) if (du, dv) != (0, 0)),
                                         key=lambda o: (o[0] ** 2 + o[1] ** 2, o[1], o[0])), dtype=np.int64)


def truth_near(grid_m: np.ndarray, pixels: np.ndarray, radius_px: int = 1) -> Truth:
    """The depth of ``grid_m`` (H,W; NaN where no truth) at ``pixels`` (N,2), or at the nearest pixel with a depth
    within ``radius_px`` (0 or 1) of it: offset (0, 0) first, then the 4-neighbours, then the diagonals (each in
    row-major order); NaN where none."""
    h, w = grid_m.shape
    px = np.asarray(pixels, dtype=np.int64).reshape(-1, 2)
    depth = np.full(len(px), np.nan)
    used = px.copy()
    for du, dv in _NEIGHBOURS[: 1 if radius_px == 0 else len(_NEIGHBOURS)]:
        c, r = px[:, 0] + du, px[:, 1] + dv
        ok = np.isnan(depth) & (c >= 0) & (c < w) & (r >= 0) & (r < h)
        vals = np.full(len(px), np.nan)
        vals[ok] = grid_m[r[ok], c[ok]]
        hit = ok & np.isfinite(vals)
        depth[hit] = vals[hit]
        used[hit] = np.stack([c[hit], r[hit]], axis=1)
    return Truth(depth, used, np.full(len(px), -1, np.int64))


def lidar_truth(nusc, cam_token: str, pixels: np.ndarray, size_wh: tuple[int, int], radius_px: int = 1) -> Truth:
    """The projected LIDAR_TOP depth (:func:`r4dyn.eval.groundtruth.lidar_ground_truth`) at ``pixels`` (N,2) or
    near them (:func:`truth_near`)."""

    w, h = size_wh
    gt = lidar_ground_truth(nusc, cam_token, (w, h), classes=False)
    grid = np.full((h, w), np.nan)
    grid[gt.uv[:, 1], gt.uv[:, 0]] = gt.depth
    return truth_near(grid, pixels, radius_px)


def _in_boxes(nusc, cam_token: str, tokens: tuple[str, ...], points_global_m: np.ndarray, box_of: np.ndarray,
              bev: bool) -> tuple[np.ndarray, np.ndarray]:
    """(in its own box (N,), in some other supervision box (N,)) for points (N,3) in the global frame; ``box_of``
    (N,) the own box index into ``tokens``. ``bev``: test the footprint only (z set to each box's centre height),
    grown by :data:`FOOTPRINT_FACTOR`."""
    from nuscenes.utils.geometry_utils import points_in_box

    boxes = {b.token: b for b in nusc.get_boxes(cam_token)}
    own = np.zeros(len(points_global_m), bool)
    other = np.zeros(len(points_global_m), bool)
    for m, tok in enumerate(tokens):
        box = boxes[tok]
        pts = points_global_m.copy()
        if bev:
            pts[:, 2] = box.center[2]
        inside = points_in_box(box, pts.T, wlh_factor=FOOTPRINT_FACTOR if bev else 1.0)
        own |= inside & (box_of == m)
        other |= inside & (box_of != m)
    return own, other


def causes(nusc, trace: SupervisionTrace, truth: Truth) -> dict[str, np.ndarray]:
    """Per supervised pixel: ``ratio`` d_j / truth at r_j; ``surface`` at r_j: 'own box', 'other box', 'static' or
    'no truth' (the truth back-projected with the trace's network intrinsics); ``point``: 'in footprint' or
    'outside' (the radar point against its box's footprint); ``copy``."""
    n = len(trace)
    ratio = trace.radar_depth_m / truth.depth_m
    px = truth.pixel.astype(np.float64)
    rays = np.linalg.solve(trace.K_network, np.stack([px[:, 0], px[:, 1], np.ones(n)]))
    surf_cam = (rays * truth.depth_m[None, :]).T
    ok = np.isfinite(truth.depth_m)
    surf_g = apply_transform(trace.T_global_from_cam, np.where(ok[:, None], surf_cam, 0.0))
    s_own, s_other = _in_boxes(nusc, trace.cam_token, trace.annotations, surf_g, trace.box, bev=False)
    pt_g = apply_transform(trace.T_global_from_cam, trace.point_cam_m)
    p_own, _ = _in_boxes(nusc, trace.cam_token, trace.annotations, pt_g, trace.box, bev=True)
    surface = np.where(~ok, "no truth", np.where(s_own, "own box", np.where(s_other, "other box", "static")))
    return {"ratio": ratio, "surface": surface, "point": np.where(p_own, "in footprint", "outside"),
            "copy": trace.copy}


def consistency_rows(traces: list[SupervisionTrace], per_pixel: list[dict[str, np.ndarray]],
                     instances: list[np.ndarray] | None = None) -> dict:
    """The section-1 figures over many frames: W = 1 shares per box motion (and, with the synthetic world's
    ``instances`` at p, on no annotated object), the ratio bins, the share of ratios < 0.8 per box motion, and the
    causes of ratios < 0.8 (shares of those pixels). ``traces`` and ``per_pixel`` pair up frame by frame (frames
    without supervised pixels may be left out of ``per_pixel`` only when they are empty). Returns a JSON-ready
    dict."""
    motion = Counter()
    for t in traces:
        motion.update(t.motion[b] for b in t.box)
    n = sum(len(t) for t in traces)
    ratio = np.concatenate([c["ratio"] for c in per_pixel]) if per_pixel else np.zeros(0)
    has = np.isfinite(ratio)
    out: dict = {"frames": len(traces), "supervised_pixels": int(n), "with_truth": int(has.sum()),
                 "motion_share": {k: motion[k] / max(n, 1) for k in ("parked", "oncoming", "leading", "stopped",
                                                                     "pedestrian", "other")}}
    if instances is not None:
        inst = np.concatenate(instances) if instances else np.zeros(0, np.int64)
        out["on_no_object_share"] = float((inst == 0).mean()) if len(inst) else float("nan")
    r = ratio[has]
    out["ratio_share"] = {label: float(((r >= lo) & (r < hi)).mean()) if len(r) else float("nan")
                          for label, lo, hi in RATIO_BINS}
    near = has & (ratio < 0.8)
    keys = {k: np.concatenate([c[k] for c in per_pixel]) for k in ("surface", "point", "copy")} if per_pixel else {}
    combos = Counter()
    if near.any():
        for s, p, c in zip(keys["surface"][near], keys["point"][near], keys["copy"][near], strict=True):
            combos[(("copy" if c else "own pixel"), str(s), str(p))] += 1
    m = int(near.sum())
    out["near_pixels"] = m
    motion_px = np.concatenate([np.asarray(t.motion, dtype=object)[np.asarray(t.box)] if len(t) else
                                np.zeros(0, dtype=object) for t in traces]) if traces else np.zeros(0, dtype=object)
    out["near_share_by_motion"] = {k: float(near[has & (motion_px == k)].mean()) if (has & (motion_px == k)).any()
                                   else float("nan") for k in ("parked", "oncoming", "leading", "stopped")}
    out["near_causes"] = {" / ".join(k): v / m for k, v in sorted(combos.items(), key=lambda kv: -kv[1])} if m else {}
    out["near_by"] = {
        "r_j is a copy": float(keys["copy"][near].mean()) if m else float("nan"),
        "surface at r_j: own box": float((keys["surface"][near] == "own box").mean()) if m else float("nan"),
        "surface at r_j: other box": float((keys["surface"][near] == "other box").mean()) if m else float("nan"),
        "surface at r_j: static world": float((keys["surface"][near] == "static").mean()) if m else float("nan"),
        "radar point outside its box footprint": float((keys["point"][near] == "outside").mean()) if m else
        float("nan"),
    }
    return out


def measure(ds, tokens: list[str], truths: tuple[str, ...] = ("lidar",),
            offsets: tuple[int, ...] = R.SUPERVISION_SWEEP_OFFSETS) -> dict[str, dict]:
    """``{truth: consistency_rows(...)}`` over the CAM_FRONT records ``tokens`` of ``ds`` for each of ``truths``
    ('dense', 'lidar'); each frame is traced once for all of them."""
    traces = []
    per_pixel: dict[str, list] = {t: [] for t in truths}
    instances: list[np.ndarray] = []
    for tok in tokens:
        tr = trace_supervision(ds, tok, offsets)
        traces.append(tr)
        if not len(tr):
            continue
        for truth in truths:
            if truth == "dense":  # one read for r_j and p
                both = dense_truth(ds.nusc, tok, np.concatenate([tr.source, tr.pixel]), ds.size_wh)
                n = len(tr)
                tru = Truth(both.depth_m[:n], both.pixel[:n], both.instance[:n])
                instances.append(both.instance[n:])
            else:
                tru = lidar_truth(ds.nusc, tok, tr.source, ds.size_wh)
            per_pixel[truth].append(causes(ds.nusc, tr, tru))
    return {t: consistency_rows(traces, per_pixel[t], instances if t == "dense" else None) for t in truths}


def key_frames(ds) -> list[str]:
    """The CAM_FRONT key-frame tokens among ``ds``'s items (in item order)."""
    return [tok for tok, _ in ds.items if ds.nusc.get("sample_data", tok)["is_key_frame"]]

