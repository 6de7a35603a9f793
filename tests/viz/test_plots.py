"""Training curves from Lightning's metrics.csv files and the bars of a results.json."""

from __future__ import annotations

import pytest

from endomotion.errors import EndomotionError
from endomotion.viz.plots import plot_results_bars, plot_training_curves, read_metrics

from .samples import PNG_MAGIC, _results, _write_metrics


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
