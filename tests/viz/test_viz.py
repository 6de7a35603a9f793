"""Visualisation: alignment blends, curves/bars and the self-contained HTML report (with a headless browser)."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
import torch

from endomotion.errors import EndomotionError
from endomotion.geometry import warp_to_target
from endomotion.io.video import probe
from endomotion.viz.blend import blend, prediction_blend, side_by_side, write_blend_png, write_blend_video
from endomotion.viz.plots import plot_results_bars, plot_training_curves, read_metrics
from endomotion.viz.report import write_report

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
H, W = 60, 80


def _grey_texture(seed: int = 0) -> torch.Tensor:
    """A smooth grey texture (R = G = B), (3, H, W) in [0, 1]."""
    g = torch.Generator().manual_seed(seed)
    small = torch.rand(1, 1, H // 6, W // 6, generator=g)
    img = torch.nn.functional.interpolate(small, size=(H, W), mode="bicubic", align_corners=True)[0].clamp(0, 1)
    return img.expand(3, H, W).contiguous()


def _pan(k: float) -> torch.Tensor:
    duv = torch.zeros(4, 2)
    duv[:, 0] = k
    return duv


# ---- blend -------------------------------------------------------------------------------------------------------


def test_blend_identical_frames_zero_motion_is_grey():
    img = _grey_texture()
    out = prediction_blend(img, img, torch.zeros(4, 2))
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    o = out.astype(int)
    assert np.abs(o[..., 0] - o[..., 2]).max() <= 1
    assert np.abs(o[..., 1] - o[..., 2]).max() <= 1
    assert o.mean() > 20  # not black


def test_blend_shift_wrong_motion_shows_fringes_right_motion_aligns():
    f_t = _grey_texture(1)
    true = _pan(6.0)
    mask_t = warp_to_target(torch.ones(1, 1, H, W), true[None])[0, 0] > 0.99
    mask = mask_t.numpy()
    # What the camera sees after panning right by 6 px; new content (grey 0.5) enters at the right edge.
    f_tn = torch.where(mask_t, warp_to_target(f_t[None], true[None])[0], torch.full((3, H, W), 0.5))
    good = prediction_blend(f_t, f_tn, true).astype(int)
    bad = prediction_blend(f_t, f_tn, torch.zeros(4, 2)).astype(int)
    assert mask.sum() > 0.8 * H * W
    assert np.abs(good[..., 0] - good[..., 2])[mask].max() <= 2
    assert np.abs(bad[..., 0] - bad[..., 2]).max() > 40  # yellow/blue fringes
    # Outside the valid area only the current view (blue) shows.
    assert good[..., 0][~mask].max() <= 1 and good[..., 2][~mask].max() > 0


def test_blend_inputs_and_masks():
    img = _grey_texture(2)
    cur = torch.ones(3, H, W) * 0.5
    out = blend(cur, img, None)
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    mask = torch.zeros(H, W, dtype=torch.bool)
    out = blend(cur, img, mask)
    assert out[..., :2].max() == 0 and abs(int(out[..., 2].mean()) - 128) <= 1
    with pytest.raises(ValueError):
        blend(cur, img[:, :10], None)
    with pytest.raises(ValueError):
        blend(cur, img, torch.ones(H + 1, W))
    # uint8 (H, W, 3) frames and a (1, 4, 2) motion are accepted too.
    u8 = (img.permute(1, 2, 0).numpy() * 255).round().astype(np.uint8)
    out = prediction_blend(u8, u8, np.zeros((1, 4, 2), np.float32))
    assert out.shape == (H, W, 3) and np.abs(out[..., 0].astype(int) - out[..., 2]).max() <= 1
    # A motion given at another resolution is rescaled to the frames'.
    out = prediction_blend(img, img, torch.zeros(4, 2), duv_size=(240, 320))
    assert out.shape == (H, W, 3)


def test_side_by_side_shapes():
    a = np.zeros((H, W, 3), np.uint8)
    b = np.full((H - 10, W + 4, 3), 200, np.uint8)
    out = side_by_side([a, b], ["predicted", "Taylor O(1)"])
    assert out.dtype == np.uint8 and out.shape[1] == 2 * W + 4 and out.shape[0] > H and out.shape[2] == 3
    assert out[:20].max() == 255  # title text drawn
    with pytest.raises(ValueError):
        side_by_side([a], ["x", "y"])


def test_write_png_and_video(tmp_path):
    img = prediction_blend(_grey_texture(), _grey_texture(), torch.zeros(4, 2))
    p = write_blend_png(tmp_path / "figures" / "blend.png", img)
    assert p.read_bytes()[:8] == PNG_MAGIC
    frames = [prediction_blend(_grey_texture(), _grey_texture(), _pan(k)) for k in range(4)]
    v = write_blend_video(tmp_path / "blend.mp4", frames, fps=5)
    info = probe(v, count=True)
    assert (info.height, info.width, info.frame_count) == (H, W, 4)
    odd = write_blend_video(tmp_path / "odd.mp4", [f[:-1, :-1] for f in frames[:2]])
    assert probe(odd, count=True).frame_count == 2
    assert not list(tmp_path.glob(".*.tmp*"))  # atomic: no temporary files left


# ---- curves and bars ---------------------------------------------------------------------------------------------

METRICS_V0 = """epoch,step,train/loss_step,train/loss_epoch,train/mpd_epoch,val/mpd,val/mpd_anchor,val/taylor_o1,val/taylor_o1_anchor,val/taylor_o2,val/taylor_o2_anchor
0,9,2.5,,,,,,,,
0,19,2.1,,,,,,,,
0,19,,,,3.1,4.0,3.5,4.6,3.9,5.2
0,19,,2.3,3.3,,,,,,
1,29,1.9,,,,,,,,
1,39,1.7,,,,,,,,
1,39,,,,2.9,3.8,3.5,4.6,3.9,5.2
1,39,,1.8,3.0,,,,,,
"""
METRICS_V1 = """epoch,step,train/loss_step,val/mpd,val/mpd_anchor,val/taylor_o1,val/taylor_o1_anchor,val/taylor_o2,val/taylor_o2_anchor,train/loss_epoch
2,49,1.5,,,,,,,
2,59,1.4,,,,,,,
2,59,,2.7,3.5,3.5,4.6,3.9,5.2,
2,59,,,,,,,,1.45
"""


def _write_metrics(root: Path) -> list[Path]:
    files = []
    for i, text in enumerate((METRICS_V0, METRICS_V1)):
        f = root / "logs" / f"version_{i}" / "metrics.csv"
        f.parent.mkdir(parents=True)
        f.write_text(text)
        files.append(f)
    return files


def _results() -> dict:
    def m(mean, std, median, base):
        return {"mean": mean, "std": std, "median": median, "vs_taylor_o1": (mean - base) / base}

    return {
        "target": "estimator",
        "sigma": 1.84,
        "split": "test",
        "db": "/data/runs/cholec80_db",
        "library_version": "0.1.0",
        "subsets": {
            "anchor": {"n": 412, "methods": {"taylor_o1": m(5.91, 3.20, 5.10, 5.91), "taylor_o2": m(6.83, 3.95, 5.88, 5.91),
                                             "resnet18": m(4.62, 2.71, 3.95, 5.91)},
                       "wilcoxon": {"taylor_o1 vs resnet18": {"statistic": 10233.0, "p": 1.2e-21},
                                    "taylor_o1 vs taylor_o2": {"statistic": 30512.0, "p": 3.4e-05},
                                    "taylor_o2 vs resnet18": {"statistic": 8120.0, "p": 6.0e-30}}},
            "all": {"n": 2048, "methods": {"taylor_o1": m(3.12, 2.40, 2.51, 3.12), "taylor_o2": m(3.60, 2.90, 2.80, 3.12),
                                          "resnet18": m(2.95, 2.10, 2.33, 3.12)},
                    "wilcoxon": {"taylor_o1 vs resnet18": {"statistic": 801234.0, "p": 2.0e-06}}},
        },
    }


def test_read_metrics_concatenates_versions(tmp_path):
    files = _write_metrics(tmp_path)
    rows = read_metrics(files)
    assert len(rows) == 12 and rows[-1] == {"epoch": 2.0, "step": 59.0, "train/loss_epoch": 1.45}
    assert read_metrics(tmp_path / "logs") == rows  # a logs/ folder: version_N in order


def test_plot_training_curves(tmp_path):
    files = _write_metrics(tmp_path)
    out = plot_training_curves(files, tmp_path / "figures" / "curves.png")
    assert out.read_bytes()[:8] == PNG_MAGIC
    one = plot_training_curves(files[0], tmp_path / "curves0.png")
    assert one.read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(EndomotionError):
        plot_training_curves(tmp_path / "nope.csv", tmp_path / "x.png")
    empty = tmp_path / "empty.csv"
    empty.write_text("epoch,step,lr\n0,1,0.001\n")
    with pytest.raises(EndomotionError):
        plot_training_curves(empty, tmp_path / "x.png")


def test_plot_results_bars(tmp_path):
    out = plot_results_bars(_results(), tmp_path / "bars.png")
    assert out.read_bytes()[:8] == PNG_MAGIC
    with pytest.raises(EndomotionError):
        plot_results_bars({"subsets": {}}, tmp_path / "x.png")


# ---- report ------------------------------------------------------------------------------------------------------


@pytest.fixture
def run_dir(tmp_path) -> Path:
    d = tmp_path / "run"
    d.mkdir()
    (d / "results.json").write_text(json.dumps(_results(), indent=2))
    plot_results_bars(_results(), d / "results_bars.png")
    plot_training_curves(_write_metrics(tmp_path), d / "figures" / "training_curves.png")
    (d / "config.yaml").write_text("model:\n  backbone: resnet18\n  dn: 25\ntrain:\n  lr: 2.0e-4  # <tuned>\n")
    return d


def test_report_self_contained(run_dir):
    html_path, md_path = write_report(run_dir, title="resnet18 on cholec80")
    assert html_path == run_dir / "report.html" and md_path == run_dir / "report.md"
    page = html_path.read_text()
    assert 'id="results-table"' in page
    for m in ("taylor_o1", "taylor_o2", "resnet18"):
        assert m in page
    assert "resnet18 on cholec80" in page and "cholec80_db" in page
    assert "&lt;tuned&gt;" in page  # config shown, escaped, in a <pre>
    low = page.lower()
    assert 'src="http' not in low and 'href="http' not in low and "<link" not in low and "url(" not in low
    imgs = re.findall(r"<img\b[^>]*>", page)
    assert len(imgs) == 2
    for tag in imgs:
        assert 'class="figure-img"' in tag and 'src="data:image/png;base64,' in tag
    assert "results_bars.png" in page and "figures/training_curves.png" in page
    assert "endomotion" in page and "library commit" in page
    md = md_path.read_text()
    assert "| resnet18 |" in md and "figures/training_curves.png" in md and "backbone: resnet18" in md


def test_report_shows_further_evaluations(run_dir):
    other = {**_results(), "target": "estimator"}
    (run_dir / "vs_estimator").mkdir()
    (run_dir / "vs_estimator" / "results.json").write_text(json.dumps(other))
    html_path, md_path = write_report(run_dir)
    page = html_path.read_text()
    assert 'id="results-table"' in page and 'id="results-table-vs_estimator"' in page
    assert "against the estimator" in page and "### vs_estimator" in md_path.read_text()


def test_report_without_results_fails(tmp_path):
    with pytest.raises(EndomotionError, match="no results.json"):
        write_report(tmp_path)
    assert not (tmp_path / "report.html").exists()


def _chromium() -> str | None:
    return next((p for p in ("/usr/bin/chromium", shutil.which("chromium"), shutil.which("chromium-browser")) if p
                 and Path(p).exists()), None)


def test_report_loads_in_headless_chromium(run_dir, tmp_path):
    exe = _chromium()
    if exe is None:
        pytest.skip("chromium not installed (apt-get install chromium); the browser test needs it")
    html_path, _ = write_report(run_dir)
    profile = tmp_path / "chromium-profile"
    cmd = [exe, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run", "--disable-background-networking",
           "--disable-component-update", "--disable-sync", f"--user-data-dir={profile}",
           "--virtual-time-budget=5000", "--dump-dom", html_path.resolve().as_uri()]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=120, env={"HOME": str(tmp_path), "PATH": "/usr/bin:/bin"})
    assert r.returncode == 0, r.stderr[-2000:]
    dom = r.stdout
    assert 'id="results-table"' in dom and "resnet18" in dom
    loaded = re.search(r'data-images-loaded="(\d+)"', dom)
    total = re.search(r'data-images-total="(\d+)"', dom)
    assert loaded and total, "the page's load handler did not run"
    assert int(total.group(1)) == 2
    assert int(loaded.group(1)) == int(total.group(1)) > 0
