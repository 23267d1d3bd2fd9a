"""Working with other tools: predictions at the image's resolution, folders, disparities (Monodepth2's format),
scoring external predictions with ``r4dyn eval --pred-dir``, and progress lines that show in logs."""

from __future__ import annotations

import io
import re

import cv2
import numpy as np
import pytest

from r4dyn.cli import main
from simradar.progress import Progress


@pytest.fixture(scope="module")
def run(synth_root, tmp_path_factory):
    out = tmp_path_factory.mktemp("interop") / "run"
    assert main(["train", "--preset", "baseline", "--data", f"nuscenes:{synth_root}", "--out", str(out),
                 "--max-steps", "1", "--batch-size", "1", "--set", "size_wh=[128,64]", "--quiet",
                 "--split", "all"]) == 0
    return out


def test_progress_lines_in_a_log():
    t = [0.0]
    log = io.StringIO()
    with Progress(10, "job", "scene", stream=log, every_s=30.0, clock=lambda: t[0]) as p:
        for _ in range(10):
            t[0] += 10.0
            p.update(loss="0.5")
    lines = log.getvalue().splitlines()
    # the first item, then every 30 s (items 4 and 7), then the last
    assert [ln.split(",")[0] for ln in lines] == ["job: 1/10 scenes (10 %)", "job: 4/10 scenes (40 %)",
                                                 "job: 7/10 scenes (70 %)", "job: 10/10 scenes (100 %)"]
    assert "10 s/scene" in lines[0] and "0:01:30 left" in lines[0] and "loss 0.5" in lines[0]
    assert "0:01:40 in all" in lines[-1]
    quiet = io.StringIO()
    with Progress(10, "job", stream=quiet, enabled=False) as p:
        p.update(10)
    assert quiet.getvalue() == ""


def test_commands_print_progress_lines_when_not_a_terminal(run, synth_root, tmp_path, capsys):
    assert main(["eval", str(run), "--data", f"nuscenes:{synth_root}", "--split", "all",
                 "--out", str(tmp_path / "e")]) == 0
    err = capsys.readouterr().err
    assert re.search(r"^r4dyn eval run: (\d+)/\1 images \(100 %\)", err, flags=re.M), err
    assert main(["train", "--preset", "baseline", "--data", f"nuscenes:{synth_root}", "--out", str(tmp_path / "t"),
                 "--max-steps", "2", "--batch-size", "1", "--set", "size_wh=[64,64]", "--split", "all"]) == 0
    err = capsys.readouterr().err
    assert "r4dyn train baseline: 1/2 steps (50 %)" in err and "r4dyn train baseline: 2/2 steps (100 %)" in err


def test_predict_writes_at_the_input_resolution_and_disparities(run, synth_root, tmp_path):
    image = sorted((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))[0]
    h0, w0 = cv2.imread(str(image)).shape[:2]
    assert main(["predict", str(run), str(image), "--out", str(tmp_path / "in"), "--save-disp", "npz"]) == 0
    assert main(["predict", str(run), str(image), "--out", str(tmp_path / "net"), "--resolution", "network"]) == 0
    full = np.load(tmp_path / "in" / f"{image.stem}_depth.npy")
    small = np.load(tmp_path / "net" / f"{image.stem}_depth.npy")
    assert full.shape == (h0, w0) and small.shape == (64, 128)
    png = cv2.imread(str(tmp_path / "in" / f"{image.stem}_depth.png"), cv2.IMREAD_UNCHANGED)
    assert png.shape == (h0, w0) and np.abs(png / 256.0 - full).max() <= 1 / 512 + 1e-6
    with np.load(tmp_path / "in" / f"{image.stem}_disp.npz") as z:
        np.testing.assert_allclose(z["disp"], 1.0 / full, rtol=1e-6)
    from r4dyn.eval.upsample import upsample_depth

    np.testing.assert_allclose(full, upsample_depth(small, (w0, h0)), rtol=1e-5)


def test_predict_folder_and_errors(run, synth_root, tmp_path, capsys):
    folder = tmp_path / "imgs"
    folder.mkdir()
    src = sorted((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))[:2]
    for p in src:
        (folder / p.name).write_bytes(p.read_bytes())
    (folder / "notes.txt").write_text("not an image")
    assert main(["predict", str(run), str(folder), "--out", str(tmp_path / "o")]) == 0
    assert sorted(p.name for p in (tmp_path / "o").glob("*_depth.npy")) == sorted(f"{p.stem}_depth.npy" for p in src)
    capsys.readouterr()
    (tmp_path / "empty").mkdir()
    assert main(["predict", str(run), str(tmp_path / "empty"), "--out", str(tmp_path / "o2")]) == 2
    assert "no .jpg / .jpeg / .png images in folder" in capsys.readouterr().err
    assert main(["predict", str(run), str(folder), str(src[0]), "--out", str(tmp_path / "o3")]) == 2
    assert "two inputs named" in capsys.readouterr().err


def test_pred_dir_scores_like_the_checkpoint(run, synth_root, tmp_path, capsys):
    from r4dyn.eval.results import read_results

    data = ["--data", f"nuscenes:{synth_root}", "--split", "all"]
    assert main(["eval", str(run), *data, "--out", str(tmp_path / "ckpt")]) == 0
    pred = tmp_path / "pred"
    assert main(["predict", str(run), str(synth_root / "samples" / "CAM_FRONT"), "--out", str(pred),
                 "--save-disp", "npz"]) == 0
    ref = read_results(tmp_path / "ckpt" / "metrics.json")
    for kind, rtol in (("depth", 1e-5), ("disp", 1e-5), ("png", 2e-3)):
        assert main(["eval", "--pred-dir", str(pred), "--pred-kind", kind, "--median-scaling", "off", *data,
                     "--out", str(tmp_path / kind)]) == 0
        got = read_results(tmp_path / kind / "metrics.json")
        assert set(got.metrics) == set(ref.metrics) and got.counts == ref.counts
        for key, m in ref.metrics.items():
            for metric, value in m.items():
                np.testing.assert_allclose(got.metrics[key][metric], value, rtol=rtol, atol=1e-9,
                                           err_msg=f"{kind} {key} {metric}")
    # auto median scaling: on for disparities (no scale), off for metric depth
    assert main(["eval", "--pred-dir", str(pred), "--pred-kind", "disp", *data, "--out", str(tmp_path / "ms")]) == 0
    assert read_results(tmp_path / "ms" / "metrics.json").info["median_scaling"] is True
    assert read_results(tmp_path / "depth" / "metrics.json").info["median_scaling"] is False
    # one stacked (N, H, W) disparity file in a shuffled order, as Monodepth2's --save_pred_disps writes
    files = sorted(pred.glob("*_disp.npz"))[::-1]
    stack = np.stack([np.load(f)["disp"].squeeze() for f in files])
    np.save(tmp_path / "disps.npy", stack)
    order = tmp_path / "order.txt"
    order.write_text("".join(f"samples/CAM_FRONT/{f.name[:-len('_disp.npz')]}.jpg\n" for f in files))
    assert main(["eval", "--pred-dir", str(tmp_path / "disps.npy"), "--pred-order", str(order), "--pred-kind",
                 "disp", "--median-scaling", "off", *data]) == 0
    stacked = read_results(tmp_path / "disps_eval" / "metrics.json")
    per_file = read_results(tmp_path / "disp" / "metrics.json")
    assert stacked.counts == per_file.counts
    for key, m in per_file.metrics.items():
        for metric, value in m.items():
            np.testing.assert_allclose(stacked.metrics[key][metric], value, rtol=1e-12, err_msg=f"{key} {metric}")
    capsys.readouterr()
    order.write_text(order.read_text().split("\n", 1)[1])  # one name short
    assert main(["eval", "--pred-dir", str(tmp_path / "disps.npy"), "--pred-order", str(order), "--pred-kind",
                 "disp", *data, "--out", str(tmp_path / "y")]) == 2
    assert "names for the" in capsys.readouterr().err
    assert main(["eval", "--pred-dir", str(tmp_path / "disps.npy"), "--pred-kind", "disp", *data]) == 2
    assert "needs --pred-order" in capsys.readouterr().err
    next(pred.glob("*_depth.npy")).unlink()
    assert main(["eval", "--pred-dir", str(pred), *data, "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "no depth prediction in" in err and "Traceback" not in err
    assert main(["eval", str(run), "--pred-dir", str(pred), *data]) == 2
    assert "not both" in capsys.readouterr().err


def test_read_prediction_formats(tmp_path):
    from r4dyn.eval.external import read_prediction
    from simradar.errors import UserError

    depth = np.full((4, 6), 8.0)
    np.save(tmp_path / "a.npy", 1.0 / depth[None])  # (1, H, W) as Monodepth2 saves one image
    np.testing.assert_allclose(read_prediction(tmp_path / "a.npy", "disp"), depth)
    np.savez(tmp_path / "b.npz", pred=depth)
    np.testing.assert_allclose(read_prediction(tmp_path / "b.npz", "depth"), depth)
    cv2.imwrite(str(tmp_path / "c.png"), np.full((4, 6), 8 * 256, np.uint16))
    np.testing.assert_allclose(read_prediction(tmp_path / "c.png", "png"), depth)
    np.save(tmp_path / "z.npy", np.zeros((4, 6)))
    with pytest.raises(UserError, match="z.npy.*> 0"):
        read_prediction(tmp_path / "z.npy", "depth")
    cv2.imwrite(str(tmp_path / "d.png"), np.full((4, 6), 9, np.uint8))
    with pytest.raises(UserError, match="16-bit"):
        read_prediction(tmp_path / "d.png", "png")


def test_pred_dir_refuses_maps_of_another_aspect_ratio(synth_root, tmp_path, capsys):
    data = ["--data", f"nuscenes:{synth_root}", "--split", "all"]
    pred = tmp_path / "pred"
    pred.mkdir()
    images = sorted((synth_root / "samples" / "CAM_FRONT").glob("*.jpg"))
    h, w = cv2.imread(str(images[0])).shape[:2]
    assert (w, h) == (400, 225)
    # 576x320 for 16:9 images (nuScenes' 1.2 % off) is a resized whole image: scored
    for img in images:
        np.save(pred / f"{img.stem}_depth.npy", np.full((320, 576), 10.0))
    assert main(["eval", "--pred-dir", str(pred), *data, "--out", str(tmp_path / "ok")]) == 0
    for shape in ((10, 10), (212, 400)):  # square maps; 6 % off
        for img in images:
            np.save(pred / f"{img.stem}_depth.npy", np.full(shape, 10.0))
        capsys.readouterr()
        assert main(["eval", "--pred-dir", str(pred), *data, "--out", str(tmp_path / "bad")]) == 2
        err = capsys.readouterr().err
        lines = [ln for ln in err.splitlines() if "error:" in ln]
        assert "Traceback" not in err and len(lines) == 1 and re.match(
            rf"r4dyn: error: bad prediction {re.escape(str(pred))}/\S+_depth\.npy: a {shape[1]}x{shape[0]} map for "
            r"a 400x225 image", lines[0])
    assert not (tmp_path / "bad").exists()
