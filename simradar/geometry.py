"""Rigid transforms, projection and image-geometry helpers (numpy; the simulator never imports torch)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def make_transform(rotation: np.ndarray, translation: np.ndarray) -> np.ndarray:
    """4x4 homogeneous transform from a (3,3) rotation matrix and a (3,) translation."""
    T = np.eye(4)
    T[:3, :3] = np.asarray(rotation, float).reshape(3, 3)
    T[:3, 3] = np.asarray(translation, float).reshape(3)
    return T


def transform_from_quaternion(q_wxyz, translation) -> np.ndarray:
    """4x4 transform from a nuScenes-style (w, x, y, z) quaternion and a translation."""
    w, x, y, z = (float(v) for v in q_wxyz)
    return make_transform(Rotation.from_quat([x, y, z, w]).as_matrix(), translation)


def transform_from_xyz_yaw(x: float, y: float, z: float, yaw_rad: float = 0.0) -> np.ndarray:
    return make_transform(Rotation.from_euler("z", yaw_rad).as_matrix(), [x, y, z])


#: Tolerance of :func:`is_rotation`: the largest entry of |R R^T - I| and |det R - 1|. Calibration files print
#: 7 significant digits (KITTI's are orthonormal to 1e-7); 1e-3 also admits a rotation typed with 3 decimals
#: and still refuses any scale, shear or reflection worth the name.
ROTATION_TOL = 1e-3


def is_rotation(R: np.ndarray) -> bool:
    """True when R (3,3) is finite, orthonormal and right-handed within :data:`ROTATION_TOL`."""
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.isfinite(R).all():
        return False
    return bool(np.abs(R @ R.T - np.eye(3)).max() < ROTATION_TOL and abs(np.linalg.det(R) - 1.0) < ROTATION_TOL)


def is_rigid_transform(T: np.ndarray) -> bool:
    """True when T is a finite 4x4 rigid transform: a rotation (:func:`is_rotation`), any translation and the last
    row (0, 0, 0, 1)."""
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        return False
    return bool(np.abs(T[3] - (0.0, 0.0, 0.0, 1.0)).max() < ROTATION_TOL and is_rotation(T[:3, :3]))


def matmul_portable(*factors: np.ndarray) -> np.ndarray:
    """The float64 product ``A @ B @ ...`` of small matrices (transforms, rotations; a 1-D last factor is a vector),
    left to right, each entry summed in index order from elementwise multiplies and adds: the same bits on every
    x86-64 CPU. numpy's ``@`` hands even a 4x4 product to the BLAS, whose kernel (chosen per CPU, with fused
    multiply-adds or without) changes last bits; composed into the global-frame poses they moved points by ~1e-12 m,
    enough to flip a float32 field on one CPU and not another (a ``vy_comp`` near azimuth 0 on scene-0916).
    Leading dimensions broadcast like ``@``'s."""
    out = np.asarray(factors[0], np.float64)
    for f in factors[1:]:
        B = np.asarray(f, np.float64)
        vector = B.ndim == 1
        if vector:
            B = B[:, None]
        if out.shape[-1] != B.shape[-2]:
            raise ValueError(f"matmul_portable: shapes {out.shape} and {np.shape(f)} do not chain")
        acc = out[..., :, 0:1] * B[..., 0:1, :]
        for j in range(1, out.shape[-1]):
            acc = acc + out[..., :, j:j + 1] * B[..., j:j + 1, :]
        out = acc[..., 0] if vector else acc
    return out


def invert_transform(T: np.ndarray) -> np.ndarray:
    """Inverse of a rigid 4x4 transform (T_b_from_a from T_a_from_b)."""
    R = np.asarray(T, np.float64)[:3, :3]
    Ti = np.eye(4)
    Ti[:3, :3] = R.T
    Ti[:3, 3] = -matmul_portable(R.T, T[:3, 3])
    return Ti


def affine_rows(points: np.ndarray, A: np.ndarray, b: np.ndarray | None = None) -> np.ndarray:
    """``points @ A.T + b`` for (N,3) points, A (M,3) and b (M,) (float32 points stay float32, others float64),
    as float multiplies and adds in a fixed order: ``((x A[i,0] + y A[i,1]) + z A[i,2]) + b[i]``.

    Each operation is a correctly rounded IEEE one, so the bits are the same on every x86-64 CPU; a BLAS product's
    are not (OpenBLAS picks a kernel per CPU, with fused multiply-adds or without, and float32 rounding shows in the
    output). Its cost against numpy's BLAS product, 120k points, benchmarks/bench_simradar.py (2026-12-25, this
    project's 2-core VM): float32 0.5-0.7x, float64 0.9-1.9x."""
    pts = np.asarray(points)
    dt = pts.dtype if pts.dtype in (np.float32, np.float64) else np.float64
    pts = pts.astype(dt, copy=False).reshape(-1, 3)
    A = np.asarray(A, np.float64).astype(dt)
    n, m = len(pts), len(A)
    out = np.empty((n, m), dt)
    if n == 0:
        return out
    cols = [np.ascontiguousarray(pts[:, k]) for k in range(3)]
    acc, tmp = np.empty(n, dt), np.empty(n, dt)
    offset = None if b is None else np.asarray(b, np.float64).astype(dt)
    for i in range(m):
        np.multiply(cols[0], A[i, 0], out=acc)
        np.multiply(cols[1], A[i, 1], out=tmp)
        acc += tmp
        np.multiply(cols[2], A[i, 2], out=tmp)
        acc += tmp
        if offset is not None:
            acc += offset[i]
        out[:, i] = acc
    return out


def row_norms(vectors: np.ndarray) -> np.ndarray:
    """Euclidean norm (N,) of each row of (N,3) vectors: ``sqrt((x^2 + y^2) + z^2)``, the sum in the order
    ``np.linalg.norm(v, axis=1)`` takes, so the same bits, at about a quarter of its time on 20k-50k rows (its
    reduction over the short last axis; measured 2026-12-25)."""
    v = np.asarray(vectors)
    x, y, z = v[:, 0], v[:, 1], v[:, 2]
    return np.sqrt(x * x + y * y + z * z)


def apply_transform(T: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Apply a 4x4 transform to (N,3) points; float32 points stay float32 (:func:`affine_rows`: the same bits on
    every CPU)."""
    T = np.asarray(T, np.float64)
    return affine_rows(points, T[:3, :3], T[:3, 3])


def rotate_vectors(T: np.ndarray, vectors: np.ndarray) -> np.ndarray:
    """Rotate (N,3) free vectors (velocities, normals) by the rotation part of T."""
    return affine_rows(vectors, np.asarray(T, np.float64)[:3, :3])


def project_points(points_src: np.ndarray, T_cam_from_src: np.ndarray, K: np.ndarray,
                   size_wh: tuple[int, int], min_depth_m: float = 0.1):
    """Pinhole projection of (N,3) points.

    Returns uv (N,2) pixel coordinates (u column, v row), depth_m (N,) camera z, and inside (N,)
    for points in front of the camera (z > min_depth_m) that land in [0,W) x [0,H).
    """
    # One 3x4 product P = K [R|t]: camera z is its third row because K's third row is (0, 0, 1).
    P = matmul_portable(K, np.asarray(T_cam_from_src, float)[:3, :4])
    uvw = affine_rows(points_src, P[:, :3], P[:, 3])  # float32 points stay float32, as affine_rows keeps them
    z = uvw[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / z[:, None]
    w, h = size_wh
    # NaN coordinates fail every comparison, so no separate finiteness test is needed.
    inside = (z > min_depth_m) & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    return uv, z, inside


# ---------------------------------------------------------------------------------------------- pixels
#: The toolkit's pixel convention (OpenCV's, and the nuScenes devkit's): pixel (i, j), column i and row j, has its
#: centre at the continuous image coordinates (u, v) = (i, j) and covers [i - 0.5, i + 0.5) x [j - 0.5, j + 0.5);
#: a W x H image spans [-0.5, W - 0.5) x [-0.5, H - 0.5). :func:`pixel_index` is the one rasteriser of r4dyn (the
#: LiDAR ground truth, the radar input image, the radar supervision maps and their boxes), of simradar's depth PNGs,
#: and the synthetic camera casts pixel (i, j) through (i, j). Two internal tests of simradar keep counting pixel i
#: over [i, i + 1): :func:`project_points`' ``inside`` (the image edge, half a pixel) and the see-through z-buffer
#: (a grid of its own, written and read the same way); neither is a pixel a user sees.
PIXEL_CENTRE = "pixel (i, j) is centred at (u, v) = (i, j) and covers [i - 0.5, i + 0.5) x [j - 0.5, j + 0.5)"


def pixel_index(uv: np.ndarray) -> np.ndarray:
    """(..., 2) int64 pixel (column, row) of continuous image coordinates ``uv`` (..., 2) (elementwise, so one axis's
    coordinates alone work too): ``floor(uv + 0.5)``
    (:data:`PIXEL_CENTRE`; a coordinate half-way between two centres goes to the right / lower pixel)."""
    return np.floor(np.asarray(uv, dtype=np.float64) + 0.5).astype(np.int64)


def nearest_depth_per_pixel(pixel: np.ndarray, depth_m: np.ndarray, n_pixels: int) -> np.ndarray:
    """(n_pixels,) float32: the smallest of the positive ``depth_m`` (N,) written to each flat ``pixel`` index (N,)
    in ``[0, n_pixels)``, inf where none. ``np.minimum.at`` (numpy >= 1.25's fast path for a 1-D index): 0.10 ms for
    60k points in a 576x320 image against 2.03 ms for the sort of (pixel, depth bits) keys it replaced, the same
    result (a minimum is exact whatever the order)."""
    d = np.asarray(depth_m, dtype=np.float32)
    if len(d) and not (d > 0).all():
        raise ValueError("depths must be positive")
    out = np.full(int(n_pixels), np.inf, dtype=np.float32)
    np.minimum.at(out, np.asarray(pixel, dtype=np.intp), d)
    return out


def in_image(pixels: np.ndarray, size_wh: tuple[int, int]) -> np.ndarray:
    """(...,) bool: integer ``pixels`` (..., 2) (from :func:`pixel_index`) inside a ``size_wh`` = (W, H) image."""
    p = np.asarray(pixels)
    return (p[..., 0] >= 0) & (p[..., 0] < int(size_wh[0])) & (p[..., 1] >= 0) & (p[..., 1] < int(size_wh[1]))


def crop_resize_intrinsics(K: np.ndarray, crop_xywh: tuple[float, float, float, float],
                           out_wh: tuple[int, int]) -> np.ndarray:
    """Intrinsics after cropping the window (x0, y0, w, h) and resizing it to out_wh.

    Uses cx' = (cx - x0) * s, the convention of the KITTI / Monodepth2 tooling (SPEC.md section 4).
    """
    x0, y0, w, h = crop_xywh
    sx = out_wh[0] / w
    sy = out_wh[1] / h
    K2 = np.array(K, dtype=float).copy()
    K2[0, 0] *= sx
    K2[1, 1] *= sy
    K2[0, 2] = (K[0, 2] - x0) * sx
    K2[1, 2] = (K[1, 2] - y0) * sy
    return K2


def aspect_crop_window(image_wh: tuple[int, int], aspect: float) -> tuple[int, int, int, int]:
    """Largest centred window (x0, y0, w, h) of the given width/height aspect inside an image."""
    W, H = image_wh
    if W / H >= aspect:
        w = int(round(H * aspect))
        return ((W - w) // 2, 0, w, H)
    h = int(round(W / aspect))
    return (0, (H - h) // 2, W, h)


def points_in_oriented_boxes(points_m: np.ndarray, centers_m: np.ndarray, sizes_lwh_m: np.ndarray,
                             yaws_rad: np.ndarray | None = None, rotations: np.ndarray | None = None) -> np.ndarray:
    """Index (N,) int64 of the first box holding each point, -1 for none (faces inclusive).

    Boxes (B of them) in the points' frame: centre (B,3), size length x width x height (B,3),
    orientation either `yaws_rad` (B,) about z (upright boxes, length along the heading) or
    `rotations` (B,3,3) whose columns are the box's length, width and height axes. Each box first
    selects candidates with a bounding square in x-y among the points that lie in any box's square
    (:func:`boxes_square_candidates`), so the cost is one grid lookup per point and four comparisons
    per candidate and box.
    """
    pts = np.asarray(points_m).reshape(-1, 3)
    out = np.full(len(pts), -1, dtype=np.int64)
    centers = np.asarray(centers_m, float).reshape(-1, 3)
    sizes = np.asarray(sizes_lwh_m, float).reshape(-1, 3)
    if rotations is None:
        c, s = np.cos(np.asarray(yaws_rad, float)), np.sin(np.asarray(yaws_rad, float))
        rotations = np.zeros((len(centers), 3, 3))
        rotations[:, 0, 0], rotations[:, 0, 1], rotations[:, 1, 0], rotations[:, 1, 1] = c, -s, s, c
        rotations[:, 2, 2] = 1.0
    rotations = np.asarray(rotations, float).reshape(-1, 3, 3)
    radius = np.linalg.norm(sizes / 2.0, axis=1)
    near = boxes_square_candidates(pts[:, :2], centers[:, :2], radius)
    x, y = pts[near, 0], pts[near, 1]
    for i in range(len(centers)):
        half = sizes[i] / 2.0
        r = float(radius[i])
        cand = near[(np.abs(x - centers[i, 0]) <= r) & (np.abs(y - centers[i, 1]) <= r)]
        if len(cand) == 0:
            continue
        local = (pts[cand].astype(np.float64) - centers[i]) @ rotations[i]
        hit = cand[np.all(np.abs(local) <= half, axis=1)]
        out[hit[out[hit] < 0]] = i
    return out


def boxes_square_candidates(xy_m: np.ndarray, centers_xy_m: np.ndarray, radius_m: np.ndarray,
                            cell_m: float = 1.0) -> np.ndarray:
    """Ascending indices of the points (N,2) that may lie in a box's bounding square (centre +- radius, metres, one
    frame): those in a ``cell_m`` grid cell that a square (widened by a cell) touches. A superset of the points of
    every square, so a per-box test on it finds what a test on all points finds; one lookup per point."""
    n, b = len(xy_m), len(radius_m)
    if n == 0 or b == 0:
        return np.zeros(0, dtype=np.int64)
    lo = np.floor((centers_xy_m - radius_m[:, None]) / cell_m) - 1  # (B,2) cells, widened; float until the size is
    hi = np.floor((centers_xy_m + radius_m[:, None]) / cell_m) + 1  # known to fit (no int64 overflow far out)
    origin, extent = lo.min(axis=0), hi.max(axis=0) - lo.min(axis=0) + 1
    if not np.isfinite(extent).all() or extent[0] * extent[1] > 4 * n + 4096:  # a grid that does not pay: all points
        return np.arange(n)
    lo, hi, extent = (lo - origin).astype(np.int64), (hi - origin).astype(np.int64), extent.astype(np.int64)
    grid = np.zeros((extent[0], extent[1]), dtype=bool)
    for (x0, y0), (x1, y1) in zip(lo, hi, strict=True):
        grid[x0:x1 + 1, y0:y1 + 1] = True
    ij = np.floor(np.asarray(xy_m, dtype=np.float64) / cell_m) - origin  # float: far points never overflow
    inside = (ij[:, 0] >= 0) & (ij[:, 0] < extent[0]) & (ij[:, 1] >= 0) & (ij[:, 1] < extent[1])
    idx = np.flatnonzero(inside)
    cells = ij[idx].astype(np.int64)
    return idx[grid[cells[:, 0], cells[:, 1]]]
