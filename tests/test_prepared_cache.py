"""The loader's fast paths: the prepared cache of `r4dyn cache` (the same items as the JPEG path, key by key and
through a training run; resumable; a stale or foreign cache refused with one line) and the reduced JPEG decode
(never below the network resolution)."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from r4dyn.cli import main as r4dyn_main
from r4dyn.data import NuScenesDepth
from r4dyn.data.prepared import MANIFEST, PreparedItems, decode_item, encode_item, write_cache
from r4dyn.data.spec import DataSpec
from r4dyn.data.transforms import jpeg_size_wh, load_image, reduced_factor
from r4dyn.train import load_checkpoint, train
from r4dyn.train.config import TrainConfig

SIZE = (64, 64)


def _spec(**changes) -> DataSpec:
    """Every key a dataset can carry (a training config takes LiDAR and radar supervision apart)."""
    return DataSpec(size_wh=SIZE, radar_supervision=True, radar_input=True, lidar_supervision=True,
                    day_clear_only=False, **changes)


def _same(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        if torch.is_tensor(a[k]):
            assert a[k].dtype == b[k].dtype and torch.equal(a[k], b[k]), k
        else:
            assert a[k] == b[k], k


@pytest.fixture(scope="module")
def cache(synth_root, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("prepared") / "cache"
    ds = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=_spec())
    counts = write_cache(ds, out, "all")
    assert counts == {"items": len(ds), "written": len(ds), "kept": 0}
    return out


def test_cached_items_are_the_live_items_key_by_key_augmented_and_not(synth_root, cache):
    for augment in (False, True):
        live = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=_spec(augment=augment))
        pre = PreparedItems(live, cache)
        assert len(pre) == len(live) > 0
        for i in range(len(live)):
            _same(live[i], pre[i])


def test_a_cache_of_more_keys_serves_a_run_of_fewer_with_exactly_its_keys(synth_root, cache):
    base = TrainConfig().replace({"data.size_wh": SIZE, "data.day_clear_only": False}).data  # image-only baseline
    live = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=base)
    _same(live[1], PreparedItems(live, cache)[1])


def test_item_files_round_trip_sparse_maps_and_uint8_images():
    img = torch.from_numpy(np.arange(3 * 8 * 8, dtype=np.uint8).reshape(3, 8, 8) % 251).float().div_(255.0)
    depth = torch.zeros(40, 40)
    depth[3, 5], depth[30, 1] = 12.5, 7.25
    src = torch.full((40, 40), -1, dtype=torch.int64)
    src[3, 5] = 123
    mask = depth > 0
    item = {"image": img, "radar_depth": depth, "radar_source_pixel": src, "radar_mask": mask,
            "K": torch.eye(3), "sample_token": "abc"}
    data = encode_item(item)
    packed = torch.load(__import__("io").BytesIO(data), weights_only=True)
    assert packed["image"]["uint8"].dtype == torch.uint8
    assert packed["radar_depth"]["index"].tolist() == [3 * 40 + 5, 30 * 40 + 1]  # 2 of 1600 values stored
    assert packed["radar_source_pixel"]["fill"].item() == -1
    _same(item, decode_item(data, Path("x.pt")))


def test_training_on_the_cache_gives_the_checkpoint_of_training_on_the_jpegs(synth_root, cache, tmp_path):
    cfg = TrainConfig().replace({"data.size_wh": SIZE, "data.day_clear_only": False, "data.augment": True,
                                 "data.radar_supervision": True, "data.radar_input": True,
                                 "optim.batch_size": 2, "run.tensorboard": False})
    live = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=cfg.data)
    a = train(cfg, live, tmp_path / "jpeg", max_steps=2, progress=False)
    b = train(cfg, PreparedItems(live, cache), tmp_path / "cache", max_steps=2, progress=False)
    ca, cb = load_checkpoint(a["checkpoint"]), load_checkpoint(b["checkpoint"])
    assert a["loss"] == b["loss"]
    for net in ("depth_net", "pose_net"):
        assert all(torch.equal(v, cb[net][k]) for k, v in ca[net].items())


def test_cache_cli_resumes_and_refuses_other_settings_and_foreign_folders(synth_root, tmp_path, capsys):
    out = tmp_path / "c"
    args = ["cache", "--data", f"nuscenes:{synth_root}", "--split", "all", "--size", "64x64", "--quiet",
            "--set", "data.day_clear_only=false"]
    assert r4dyn_main([*args, "--out", str(out)]) == 0
    files = sorted((out / "items").glob("*.pt"))
    before = {p: p.stat().st_mtime_ns for p in files}
    files[2].unlink()  # an interrupted run: one item missing
    capsys.readouterr()
    assert r4dyn_main([*args, "--out", str(out)]) == 0
    assert "1 written" in capsys.readouterr().out
    assert all(p.stat().st_mtime_ns == t for p, t in before.items() if p != files[2])  # the rest kept as they were

    assert r4dyn_main([*args, "--size", "96x64", "--out", str(out)]) == 2  # the last --size counts
    err = capsys.readouterr().err
    assert "data.size_wh" in err and len(err.strip().splitlines()) == 1 and "Traceback" not in err
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "notes.txt").write_text("keep")
    assert r4dyn_main([*args, "--out", str(mine)]) == 2
    assert "not empty" in capsys.readouterr().err and (mine / "notes.txt").read_text() == "keep"
    assert r4dyn_main([*args, "--out", str(synth_root / "c")]) == 2  # inside the dataroot
    assert not (synth_root / "c").exists()


def test_train_refuses_a_cache_of_other_settings_missing_items_or_a_broken_item(synth_root, cache, tmp_path, capsys):
    train_args = ["train", "--preset", "r4dyn-li", "--data", f"nuscenes:{synth_root}", "--split", "all",
                  "--max-steps", "1", "--batch-size", "1", "--quiet", "--set", "data.day_clear_only=false"]
    assert r4dyn_main([*train_args, "--set", "size_wh=[96,64]", "--cache", str(cache), "--out",
                       str(tmp_path / "r1")]) == 2
    err = capsys.readouterr().err
    assert "data.size_wh" in err and "r4dyn cache" in err and "Traceback" not in err
    half = Path(shutil.copytree(cache, tmp_path / "half"))
    next((half / "items").glob("*.pt")).unlink()
    assert r4dyn_main([*train_args, "--set", "size_wh=[64,64]", "--cache", str(half), "--out",
                       str(tmp_path / "r2")]) == 2
    assert "lacks 1 of the" in capsys.readouterr().err
    doc = json.loads((half / MANIFEST).read_text())
    doc["tables"] = "0" * 40
    (half / MANIFEST).write_text(json.dumps(doc))
    live = NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=_spec())
    with pytest.raises(Exception, match="other tables"):
        PreparedItems(live, half)
    for other in (_spec(reduced_decode=True), _spec(half_pixel=False)):  # both shape every item
        with pytest.raises(Exception, match="data.reduced_decode|data.half_pixel"):
            PreparedItems(NuScenesDepth(synth_root, "v1.0-synth", split="all", spec=other), cache)
    broken = Path(shutil.copytree(cache, tmp_path / "broken"))
    item = broken / "items" / f"{live.items[0][0]}.pt"
    item.write_bytes(item.read_bytes()[:100])
    with pytest.raises(Exception, match="not a readable cache item"):
        PreparedItems(live, broken)[0]


def test_reduced_decode_keeps_the_network_resolution_in_real_pixels(tmp_path):
    assert reduced_factor((1600, 900), (576, 320)) == 2  # 800x450 >= 576x320; 400x225 would upsample
    assert reduced_factor((1600, 900), (320, 192)) == 4  # 400x225 >= 320x192
    assert reduced_factor((1600, 900), (192, 112)) == 8  # 200x113
    assert reduced_factor((1242, 375), (576, 320)) == 1
    rng = np.random.default_rng(0)
    bgr = cv2.GaussianBlur(rng.integers(0, 255, (900, 1600, 3), dtype=np.uint8), (9, 9), 3)
    path = tmp_path / "f.jpg"
    path.write_bytes(cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, 95])[1].tobytes())
    assert jpeg_size_wh(path.read_bytes()) == (1600, 900)
    full, wh_full = load_image(str(path), (576, 320))
    red, wh_red = load_image(str(path), (576, 320), reduced=True)
    assert wh_full == wh_red == (1600, 900) and red.shape == full.shape == (3, 320, 576)
    assert not torch.equal(red, full)  # another decode, not the full one
    assert float((red - full).abs().mean()) * 255 < 2.0  # the same picture
    png = tmp_path / "f.png"
    cv2.imwrite(str(png), bgr)
    assert torch.equal(load_image(str(png), (576, 320), reduced=True)[0], load_image(str(png), (576, 320))[0])
