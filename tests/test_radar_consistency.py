"""The radar consistency measurement (is L_r zero at the true depth?) and the synthetic world's test split."""

from __future__ import annotations

import json

import numpy as np
import pytest

from r4dyn.eval import radar_consistency as RC
from simradar.geometry import apply_transform


def test_truth_near_takes_the_pixel_then_the_4_neighbours_then_the_diagonals():
    grid = np.full((4, 5), np.nan)
    grid[1, 2] = 10.0  # (col 2, row 1)
    grid[2, 4] = 7.0
    grid[0, 0] = 3.0  # diagonal of (1, 1)
    grid[1, 0] = 4.0  # 4-neighbour of (1, 1): wins over the diagonal
    t = RC.truth_near(grid, np.array([[2, 1], [3, 1], [4, 3], [1, 1], [2, 3]]))
    np.testing.assert_array_equal(t.depth_m[:4], [10.0, 10.0, 7.0, 4.0])
    assert np.isnan(t.depth_m[4])  # no truth within 1 px
    np.testing.assert_array_equal(t.pixel[:4], [[2, 1], [2, 1], [4, 2], [0, 1]])
    t0 = RC.truth_near(grid, np.array([[3, 1]]), radius_px=0)
    assert np.isnan(t0.depth_m[0])


def test_native_index_is_the_ray_nearest_to_the_network_pixel_centre():
    # 1600 px native, 128 px network (s = 0.08): network pixel 0's centre is native x = 0.5 / 0.08 - 0.5 = 5.75; the
    # synthetic camera casts native pixel i through i (centres at integers), so the nearest ray is pixel 6; pixel 1
    # at 18.25 -> 18, pixel 127 at 1593.25 -> 1593
    np.testing.assert_array_equal(RC._native_index(np.array([0, 1, 127]), 0.08, 1600), [6, 18, 1593])
    np.testing.assert_array_equal(RC._native_index(np.array([0, 3]), 1.0, 4), [0, 3])  # same size: itself


def test_consistency_rows_count_shares_by_hand():
    class T:  # the two fields consistency_rows reads of a trace
        def __init__(self, motion, box):
            self.motion, self.box = motion, np.asarray(box)

        def __len__(self):
            return len(self.box)

    traces = [T(("parked", "oncoming"), [0, 0, 1, 1]), T(("leading",), [0])]
    per_pixel = [{"ratio": np.array([1.0, 0.5, 0.7, np.nan]), "surface": np.array(["own box", "static", "own box",
                                                                                   "no truth"]),
                  "point": np.array(["in footprint", "outside", "in footprint", "outside"]),
                  "copy": np.array([False, True, True, False])},
                 {"ratio": np.array([2.0]), "surface": np.array(["static"]), "point": np.array(["outside"]),
                  "copy": np.array([False])}]
    r = RC.consistency_rows(traces, per_pixel, [np.array([0, 3, 3, 3]), np.array([5])])
    assert r["supervised_pixels"] == 5 and r["with_truth"] == 4
    assert r["motion_share"]["parked"] == pytest.approx(0.4) and r["motion_share"]["leading"] == pytest.approx(0.2)
    assert r["on_no_object_share"] == pytest.approx(0.2)
    assert r["ratio_share"] == pytest.approx({"within 10 %": 0.25, "< 0.8": 0.5, "> 1.25": 0.25})
    assert r["near_pixels"] == 2
    by = r["near_share_by_motion"]
    assert (by["parked"], by["oncoming"], by["leading"]) == (0.5, 1.0, 0.0) and np.isnan(by["stopped"])
    assert r["near_causes"] == pytest.approx({"copy / static / outside": 0.5, "copy / own box / in footprint": 0.5})
    assert r["near_by"]["r_j is a copy"] == 1.0 and r["near_by"]["surface at r_j: static world"] == 0.5
    assert r["near_by"]["radar point outside its box footprint"] == 0.5


def _dataset(root, size=(64, 32)):
    from r4dyn.data import NuScenesDepth

    return NuScenesDepth(root, "v1.0-synth", split="all", size_wh=size, radar_supervision=True)


def test_trace_reproduces_the_training_maps_and_the_truth_is_the_world(synth_root):
    """The traced W = 1 pixels are the dataset item's radar_mask and radar_depth; on the synthetic world the radar
    depth sits on the ray-cast truth for most supervised pixels (the world's radar hits the rendered bodies)."""
    from r4dyn.data import sample as S

    ds = _dataset(synth_root)
    keys = RC.key_frames(ds)
    assert keys
    n_checked = 0
    for i, (tok, _) in enumerate(ds.items):
        if tok not in keys:
            continue
        tr = RC.trace_supervision(ds, tok)
        item = ds.base_item(i)
        mask = item[S.RADAR_MASK].numpy()
        np.testing.assert_array_equal(tr.mask, mask)
        assert len(tr) == int(mask.sum())
        if len(tr):
            dep = item[S.RADAR_DEPTH].numpy()
            np.testing.assert_allclose(tr.radar_depth_m, dep[tr.pixel[:, 1], tr.pixel[:, 0]], rtol=1e-6)
            src = item[S.RADAR_SOURCE_PIXEL].numpy()[tr.pixel[:, 1], tr.pixel[:, 0]]
            np.testing.assert_array_equal(src, tr.source[:, 1] * ds.size_wh[0] + tr.source[:, 0])
            # the radar point's camera z is its depth
            np.testing.assert_allclose(tr.point_cam_m[:, 2], tr.radar_depth_m, rtol=1e-9)
            n_checked += 1
    assert n_checked >= 2
    # the 3-D box test of the surface at r_j agrees with the rendered instance map: static where the render shows
    # no body (or, for the ground seen under or beside a car inside its 3-D box, own box on the ground), the
    # supervising box where it shows one at the radar's depth
    on_static, on_body = [], []
    for tok in keys:
        tr = RC.trace_supervision(ds, tok)
        if not len(tr):
            continue
        truth = RC.dense_truth(ds.nusc, tok, tr.source, ds.size_wh)
        c = RC.causes(ds.nusc, tr, truth)
        px = truth.pixel.astype(np.float64)
        rays = np.linalg.solve(tr.K_network, np.stack([px[:, 0], px[:, 1], np.ones(len(px))]))
        surface_z_m = apply_transform(tr.T_global_from_cam, (rays * truth.depth_m[None, :]).T)[:, 2]  # ground z = 0
        bg = truth.instance == 0
        on_static += [x if not (x == "own box" and z < 0.2) else "ground in box"
                      for x, z in zip(c["surface"][bg], surface_z_m[bg], strict=True)]
        on_body += list(c["surface"][(truth.instance > 0) & (np.abs(c["ratio"] - 1) < 0.1)])
    assert len(on_static) >= 10 and np.mean([x in ("static", "no truth", "ground in box") for x in on_static]) >= 0.9
    assert np.mean([x in ("static", "no truth") for x in on_static]) >= 0.5
    assert len(on_body) >= 100 and np.mean([x == "own box" for x in on_body]) >= 0.9
    r = RC.measure(ds, keys, ("dense", "lidar"))["dense"]
    assert r["supervised_pixels"] > 100
    assert r["ratio_share"]["within 10 %"] > 0.6


def test_split_of_puts_the_last_scenes_in_test_and_keeps_train_and_val():
    from simradar.synth.dataset import split_of

    names = [f"s{i:02d}" for i in range(18)]
    base = split_of(names[:15])
    with_test = split_of(names, test_scenes=3)
    assert {n: with_test[n] for n in names[:15]} == base  # train and val unchanged
    assert [n for n in names if with_test[n] == "test"] == ["s15", "s16", "s17"]
    assert [n for n in names if with_test[n] == "val"] == ["s04", "s09", "s14"]
    assert split_of(["a", "b", "c", "d"], 1) == {"a": "train", "b": "train", "c": "val", "d": "test"}
    with pytest.raises(ValueError, match="test_scenes"):
        split_of(["a", "b"], 2)


def test_a_test_split_is_written_and_read(tmp_path):
    from r4dyn.data import NuScenesDepth
    from simradar.synth.dataset import synthesize

    synthesize(tmp_path, "nuscenes", 3, 2.0, 5, "tiny", ("clear",), test_scenes=1)
    splits = json.loads((tmp_path / "nuscenes" / "v1.0-synth" / "splits.json").read_text())
    assert splits == {"train": ["synth-005000"], "val": ["synth-005001"], "test": ["synth-005002"]}
    test = NuScenesDepth(tmp_path / "nuscenes", "v1.0-synth", split="test", size_wh=(32, 16))
    scenes = {test.nusc.get("scene", test.nusc.get("sample", test.nusc.get("sample_data", t)["sample_token"])
                            ["scene_token"])["name"] for t, _ in test.items}
    assert scenes == {"synth-005002"}
    synthesize(tmp_path / "no_test", "nuscenes", 2, 2.0, 5, "tiny", ("clear",))
    assert "test" not in json.loads((tmp_path / "no_test" / "nuscenes" / "v1.0-synth" / "splits.json").read_text())


def test_synth_cli_refuses_a_test_split_without_training_scenes(tmp_path, capsys):
    from simradar.cli.main import main

    assert main(["synth", str(tmp_path / "w"), "--scenes", "2", "--test-scenes", "2"]) == 2
    assert "--test-scenes must be in 0..1" in capsys.readouterr().err
