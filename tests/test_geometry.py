import numpy as np
import pytest

from simradar.geometry import (
    affine_rows,
    apply_transform,
    aspect_crop_window,
    crop_resize_intrinsics,
    invert_transform,
    is_rigid_transform,
    is_rotation,
    matmul_portable,
    nearest_depth_per_pixel,
    project_points,
    row_norms,
    transform_from_xyz_yaw,
)


def test_invert_transform_roundtrip():
    T = transform_from_xyz_yaw(1.0, 2.0, 3.0, 0.7)
    p = np.array([[4.0, -1.0, 0.5]])
    np.testing.assert_allclose(apply_transform(invert_transform(T), apply_transform(T, p)), p, atol=1e-12)
    np.testing.assert_allclose(apply_transform(T, np.zeros((1, 3))), [[1, 2, 3]])


def test_rotation_and_rigid_checks_known_answers():
    R = transform_from_xyz_yaw(0, 0, 0, np.radians(30.0))[:3, :3]
    assert is_rotation(R) and is_rotation(np.round(R, 3))  # a rotation typed with 3 decimals passes
    assert not is_rotation(np.diag([1.0, 1.0, -1.0]))  # a reflection: orthonormal, det -1
    assert not is_rotation(1.01 * R)  # a 1 % scale
    assert not is_rotation(R + np.array([[0, 0.01, 0], [0, 0, 0], [0, 0, 0]]))  # a shear
    assert not is_rotation(np.full((3, 3), np.nan)) and not is_rotation(np.eye(4))
    T = transform_from_xyz_yaw(1.0, -2.0, 0.5, 0.3)
    assert is_rigid_transform(T)
    bad_row = T.copy()
    bad_row[3, 0] = 0.1
    assert not is_rigid_transform(bad_row) and not is_rigid_transform(T[:3])


def test_projection_known_pixel():
    K = np.array([[500.0, 0, 320], [0, 500.0, 240], [0, 0, 1]])
    pts_cam = np.array([[1.0, -0.5, 10.0], [0.0, 0.0, -5.0], [100.0, 0.0, 1.0]])
    uv, z, inside = project_points(pts_cam, np.eye(4), K, (640, 480))
    np.testing.assert_allclose(uv[0], [370.0, 215.0])
    assert z[0] == 10.0
    assert inside.tolist() == [True, False, False]


def test_kitti_crop_to_nuscenes_aspect_matches_spec():
    # SPEC.md section 4: centred 675x375 window (x 283..958), scale 0.8533, fx ~615.7, cx ~278.7, cy ~147.5
    win = aspect_crop_window((1242, 375), 576 / 320)
    assert win == (283, 0, 675, 375)
    K = np.array([[721.5377, 0, 609.5593], [0, 721.5377, 172.854], [0, 0, 1]])
    K2 = crop_resize_intrinsics(K, win, (576, 320))
    assert K2[0, 0] == pytest.approx(615.72, abs=0.05)
    assert K2[0, 2] == pytest.approx(278.7, abs=0.1)
    assert K2[1, 2] == pytest.approx(147.5, abs=0.1)


def test_nearest_depth_per_pixel_is_the_minimum_of_each_pixel():
    got = nearest_depth_per_pixel(np.array([3, 1, 3, 3, 0]), np.array([5.0, 2.5, 0.75, 9.0, 1e-3]), 5)
    assert got.dtype == np.float32
    assert got.tolist() == [np.float32(1e-3), 2.5, np.inf, 0.75, np.inf]
    rng = np.random.default_rng(1)
    pix, depth = rng.integers(0, 500, 20000), rng.uniform(0.1, 90.0, 20000).astype(np.float32)
    want = np.full(500, np.inf, np.float32)
    for p, d in zip(pix.tolist(), depth.tolist(), strict=True):  # a plain scan, far to near order irrelevant
        want[p] = min(want[p], np.float32(d))
    assert np.array_equal(nearest_depth_per_pixel(pix, depth, 500), want)
    with pytest.raises(ValueError, match="positive"):
        nearest_depth_per_pixel(np.array([0]), np.array([0.0]), 1)


def test_affine_rows_and_matmul_portable_known_answers():
    T = transform_from_xyz_yaw(1.0, 2.0, 3.0, np.pi / 2)  # x -> y, y -> -x, then + (1, 2, 3)
    pts = np.array([[1.0, 0.0, 0.0], [0.0, 2.0, 0.5]], np.float32)
    out = apply_transform(T, pts)
    assert out.dtype == np.float32 and out.shape == (2, 3)
    np.testing.assert_allclose(out, [[1.0, 3.0, 3.0], [-1.0, 2.0, 3.5]], atol=1e-6)
    assert affine_rows(np.zeros((0, 3)), np.eye(2, 3)).shape == (0, 2)
    # the fixed order ((x a0 + y a1) + z a2) + b: 0.1 + 0.2 + 0.3 = 0.6000000000000001 in float64, 0.3 + 0.2 + 0.1 = 0.6
    assert affine_rows(np.array([[0.1, 0.2, 0.3]]), np.ones((1, 3)))[0, 0] == (0.1 + 0.2) + 0.3 != 0.6
    rng = np.random.default_rng(0)
    A, B, C = rng.normal(size=(3, 4, 4))
    v, Q = rng.normal(size=4), rng.normal(size=(5, 3, 3))
    np.testing.assert_allclose(matmul_portable(A, B, C), A @ B @ C, atol=1e-13)
    np.testing.assert_allclose(matmul_portable(A, v), A @ v, atol=1e-13)
    np.testing.assert_allclose(matmul_portable(Q, A[:3, :3]), Q @ A[:3, :3], atol=1e-13)
    assert matmul_portable(A[:3, :4], B).shape == (3, 4) and matmul_portable(A, v).shape == (4,)
    with pytest.raises(ValueError, match="do not chain"):
        matmul_portable(A[:1, :3], B)  # (1,3) @ (4,4): numpy's broadcasting alone would not refuse every such pair


def test_point_transforms_give_the_same_bits_under_every_blas_kernel(tmp_path):
    """OpenBLAS picks its kernel by CPU; the simulator's transforms must not depend on it. Here the old (Prescott,
    no FMA) kernel against this CPU's own: ``@`` gives other last bits for the float32 points on an FMA CPU (and
    for a 4x4 product on this project's VMs), the portable forms the same bytes."""
    import os
    import subprocess
    import sys

    import numpy.core._multiarray_umath as umath

    if not umath.__cpu_features__.get("FMA3"):
        pytest.skip("this CPU has no FMA kernel to compare with OpenBLAS's Prescott one")
    code = """
import hashlib, numpy as np
from simradar.geometry import apply_transform, matmul_portable, transform_from_xyz_yaw
rng = np.random.default_rng(4)
T = transform_from_xyz_yaw(1234.5, -567.8, 2.0, 0.7)
pts = (rng.normal(size=(5000, 3)) * 30).astype(np.float32)
A, B = rng.normal(size=(2, 4, 4))
for x in (pts @ T[:3, :3].T.astype(np.float32), A @ B, apply_transform(T, pts), matmul_portable(A, B)):
    print(hashlib.sha1(np.ascontiguousarray(x).tobytes()).hexdigest())
"""
    def hashes(coretype: str | None) -> list[str]:
        env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_CORETYPE"}
        env.update({"OPENBLAS_CORETYPE": coretype} if coretype else {})
        run = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, cwd=tmp_path)
        assert run.returncode == 0, run.stderr
        return run.stdout.split()

    old, own = hashes("Prescott"), hashes(None)
    assert old[0] != own[0]  # sgemm's float32 points differ (and here the 4x4 dgemm too): the comparison sees it
    assert old[2:] == own[2:]


def test_row_norms_are_np_linalg_norms_bits_at_rows_of_every_scale():
    """A (3, 4, 12) row is 13; and on rows of every scale float64 (1e-150 to 1e150) and float32 (1e-30 to 1e30)
    holds, with zeros, signed zeros, subnormals, inf and NaN, every bit equals np.linalg.norm(axis=1), which the
    simulator's bytes were pinned with."""
    assert row_norms(np.array([[3.0, 4.0, 12.0]]))[0] == 13.0
    rng = np.random.default_rng(7)
    specials = [[0, 0, 0], [-0.0, 0, -0.0], [np.inf, 1, 0], [np.nan, 1, 0], [1e-40, 0, 1e-40]]
    for dtype, exp in ((np.float64, 150), (np.float32, 30)):
        v = rng.normal(size=(20000, 3)) * 10.0 ** rng.integers(-exp, exp, size=(20000, 1))
        v = np.concatenate([specials, v]).astype(dtype)
        with np.errstate(over="ignore", invalid="ignore"):  # float32 squares past 3.4e38 are inf for both
            ours, numpys = row_norms(v), np.linalg.norm(v, axis=1)
        assert ours.dtype == numpys.dtype == dtype
        assert ours.tobytes() == numpys.tobytes()
