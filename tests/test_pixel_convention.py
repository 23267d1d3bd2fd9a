"""One pixel convention: a 3-D point lands on the same pixel through every path that rasterises it (the LiDAR ground
truth, the radar input image, the radar supervision maps, the boxes), pixel centres at integers."""

from __future__ import annotations

import numpy as np
import pytest

import r4dyn.radar as R
from r4dyn.eval.groundtruth import project_to_grid
from simradar.geometry import in_image, pixel_index

K = np.array([[100.0, 0.0, 63.5], [0.0, 100.0, 31.5], [0.0, 0.0, 1.0]])
SIZE = (128, 64)


def test_pixel_index_known_answers():
    uv = np.array([[3.49, 0.0], [3.5, -0.5], [-0.5, 63.49], [-0.51, 10.0], [127.49, 63.5], [127.5, 2.0]])
    np.testing.assert_array_equal(pixel_index(uv), [[3, 0], [4, 0], [0, 63], [-1, 10], [127, 64], [128, 2]])
    np.testing.assert_array_equal(in_image(pixel_index(uv), SIZE), [True, True, True, False, False, False])


def test_every_path_puts_a_point_on_the_same_pixel():
    rng = np.random.default_rng(0)
    # points at 8-30 m whose projections sit near half-pixel boundaries, where two conventions would disagree
    target = np.column_stack([rng.integers(2, 126, 400), rng.integers(2, 62, 400)]).astype(float)
    target += rng.choice([-0.5, 0.5], (400, 2)) + rng.uniform(-0.02, 0.02, (400, 2))
    z = rng.uniform(8.0, 30.0, 400)
    pts = np.column_stack([(target[:, 0] - K[0, 2]) * z / K[0, 0], (target[:, 1] - K[1, 2]) * z / K[1, 1], z])
    expected = pixel_index(pts[:, :2] / pts[:, 2:] * 100.0 + K[:2, 2])

    idx, uv_gt = project_to_grid(pts, K, SIZE)  # LiDAR ground truth: one point per pixel, the nearest
    np.testing.assert_array_equal(uv_gt, expected[idx])

    proj = R.project_radar(pts, np.eye(4), K, SIZE)
    np.testing.assert_array_equal(np.sort(proj.index), np.arange(400))  # all inside the image
    img = R.sparse_depth_image(proj.uv, proj.depth, SIZE)
    rows, cols = np.nonzero(img)
    np.testing.assert_array_equal(np.column_stack([cols, rows]), uv_gt[np.lexsort((uv_gt[:, 0], uv_gt[:, 1]))])
    np.testing.assert_allclose(img[uv_gt[:, 1], uv_gt[:, 0]], z[idx], rtol=1e-6)  # the same nearest point wins

    pm = R.expand.point_maps(proj.uv, proj.depth, SIZE)
    np.testing.assert_array_equal(pm.mask, img > 0)
    np.testing.assert_array_equal(pm.source_pixel[pm.mask], (rows * SIZE[0] + cols))

    one = proj.uv[:1]  # the association map's radar pixel, and a box drawn around that pixel covers it
    maps = R.bilateral_association(one, proj.depth[:1], [0], np.array([[0.0, 0.0, 127.0, 63.0]]),
                                   np.zeros(SIZE[::-1], np.float32))
    np.testing.assert_array_equal(maps.radar_pixel[0], expected[proj.index[0]])
    c, r = expected[proj.index[0]]
    ranges = R.expand.box_pixel_ranges(np.array([[c - 0.5, r - 0.5, c + 0.5, r + 0.5]]), SIZE)
    np.testing.assert_array_equal(ranges, [[c, r, c + 1, r + 1]])  # edges between pixels: exactly that pixel


@pytest.mark.parametrize("edge", [0.0, 0.25])
def test_a_box_covers_the_pixels_it_overlaps(edge):
    # box [9.5 + e, 4.5 + e, 12.5 + e, 6.5 + e]: pixel i spans [i - 0.5, i + 0.5); overlap needs a positive length
    b = np.array([[9.5 + edge, 4.5 + edge, 12.5 + edge, 6.5 + edge]])
    c0, r0, c1, r1 = R.expand.box_pixel_ranges(b, SIZE)[0]
    assert (c0, r0) == (10, 5) and (c1, r1) == ((13, 7) if edge == 0.0 else (14, 8))
