"""Motion statistics: σ, known-answer classification of every class, the distribution table and plot."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from endomotion.evaluation.stats import (
    MOTION_CLASSES,
    classify_motion,
    format_distribution,
    motion_components,
    motion_distribution,
    plot_distribution,
    sigma_of,
)
from endomotion.geometry import homography_to_duv
from endomotion.io.motion_table import MotionTable

SIZE = (240, 320)
CX, CY = (SIZE[1] - 1) / 2, (SIZE[0] - 1) / 2


def translation(dx, dy):
    """H_t_from_tn of a camera that moved by (dx, dy) px (pans right for dx > 0, moves down for dy > 0)."""
    return torch.tensor([[1.0, 0, dx], [0, 1.0, dy], [0, 0, 1.0]], dtype=torch.float64)


def about_centre(A):
    """Conjugate a 3x3 linear map so that it acts about the image centre."""
    T = translation(CX, CY)
    return T @ A @ torch.linalg.inv(T)


def scaling(s):
    """s < 1: frame t+dn covers a smaller part of frame t (corners move inwards): zoom in."""
    return about_centre(torch.diag(torch.tensor([s, s, 1.0], dtype=torch.float64)))


def rotation(deg):
    """deg > 0: corners turn clockwise on screen (y down): the camera rolls clockwise (rotate_right)."""
    a = math.radians(deg)
    R = torch.tensor([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1.0]],
                     dtype=torch.float64)
    return about_centre(R)


def duv_of(*Hs):
    return torch.stack([homography_to_duv(H, SIZE) for H in Hs])


KNOWN = [
    ("right", translation(8, 0)),
    ("left", translation(-8, 0)),
    ("down", translation(0, 8)),
    ("up", translation(0, -8)),
    ("right", translation(10, 3)),        # mostly horizontal
    ("up", translation(2, -12)),          # mostly vertical
    ("zoom_in", scaling(0.95)),
    ("zoom_out", scaling(1.05)),
    ("rotate_right", rotation(3)),
    ("rotate_left", rotation(-3)),
    ("static", translation(0.3, -0.2)),
    ("static", scaling(0.999)),
    ("mixed", translation(6, 6) @ scaling(0.95)),   # diagonal pan + zoom
    ("mixed", translation(8, 8)),                   # 45° diagonal pan
]


def test_every_class_has_a_known_answer():
    assert {c for c, _ in KNOWN} == set(MOTION_CLASSES)


@pytest.mark.parametrize("expected, H", KNOWN, ids=[f"{c}-{i}" for i, (c, _) in enumerate(KNOWN)])
def test_known_answers(expected, H):
    assert classify_motion(duv_of(H), sigma=1.0, size=SIZE).tolist() == [expected]


def test_batch_numpy_and_codes():
    duv = duv_of(*[H for _, H in KNOWN]).numpy().astype(np.float32)
    names = classify_motion(duv, 1.0)
    assert names.tolist() == [c for c, _ in KNOWN]
    codes = classify_motion(duv, 1.0, codes=True)
    assert codes.dtype == np.int64
    assert [MOTION_CLASSES[i] for i in codes] == names.tolist()


def test_pure_vertical_is_never_left():
    # the authors' classifier called vertical motion "left"; any amount, either sign, with tiny noise
    g = torch.Generator().manual_seed(0)
    for dy in (-20.0, -5.0, -2.0, 2.0, 5.0, 20.0):
        duv = duv_of(translation(0, dy)) + torch.randn(1, 4, 2, generator=g, dtype=torch.float64) * 0.05
        assert classify_motion(duv, 1.0)[0] == ("down" if dy > 0 else "up")


def test_components_signs_and_sizes():
    c = motion_components(duv_of(translation(5, -3), scaling(0.9), rotation(2)), SIZE)
    assert c.tx[0] == pytest.approx(5) and c.ty[0] == pytest.approx(-3)
    assert abs(c.zoom[0]) < 1e-9 and abs(c.rotation[0]) < 1e-9
    r = math.hypot(CX, CY)
    assert c.zoom[1] == pytest.approx(0.1 * r) and abs(c.rotation[1]) < 1e-9 and abs(c.tx[1]) < 1e-9
    a = math.radians(2)
    assert c.rotation[2] == pytest.approx(r * math.sin(a)) and c.zoom[2] == pytest.approx(r * (1 - math.cos(a)))


def test_components_in_source_aspect_units():
    """``scale``: a zoom of the source camera on a clip squashed by (6, 4.5) is a zoom along the source diagonal
    (1101 source px from the centre), translations scale per axis, the size (units of σ) does not scale."""
    duv = duv_of(translation(5, -3), scaling(0.9))
    plain = motion_components(duv, SIZE)
    same = motion_components(duv, SIZE, scale=(1.0, 1.0))
    for k in ("size", "tx", "ty", "zoom", "rotation"):
        np.testing.assert_array_equal(getattr(same, k), getattr(plain, k))
    c = motion_components(duv, SIZE, scale=(6.0, 4.5))
    assert c.tx[0] == pytest.approx(30) and c.ty[0] == pytest.approx(-13.5) and abs(c.zoom[0]) < 1e-9
    assert c.zoom[1] == pytest.approx(0.1 * math.hypot(6 * CX, 4.5 * CY)) and abs(c.rotation[1]) < 1e-9
    np.testing.assert_array_equal(c.size, plain.size)
    iso = motion_components(duv, SIZE, scale=np.full((2, 2), 3.0))
    np.testing.assert_allclose(iso.zoom, 3 * plain.zoom)
    with pytest.raises(ValueError, match="scale"):
        motion_components(duv, SIZE, scale=(1.0, 2.0, 3.0))


def test_components_from_a_known_homography():
    """``homography=`` (the live loop has it already) gives the components of solving for it."""
    from endomotion.geometry import duv_to_homography

    duv = duv_of(translation(5, -3), scaling(0.9), rotation(2))
    H = duv_to_homography(torch.as_tensor(duv, dtype=torch.float64), SIZE).numpy()
    a, b = motion_components(duv, SIZE), motion_components(duv, SIZE, homography=H)
    for k in ("size", "tx", "ty", "zoom", "rotation"):
        np.testing.assert_allclose(getattr(b, k), getattr(a, k), atol=1e-9)


def test_static_threshold_and_dominance():
    duv = duv_of(translation(2, 0))
    assert classify_motion(duv, 1.0)[0] == "right"
    assert classify_motion(duv, 2.5)[0] == "static"  # size 2 < σ
    # 60/40 split: named with dominance 0.6, mixed with 0.7
    duv = duv_of(translation(6, 4))
    assert classify_motion(duv, 1.0, dominance=0.6)[0] == "right"
    assert classify_motion(duv, 1.0, dominance=0.7)[0] == "mixed"


def test_sigma_hand_example():
    duv = np.zeros((3, 4, 2))
    duv[0] = [3.0, 4.0]   # size 5
    duv[2] = [0.0, -1.0]  # size 1; row 1 is still: size 0
    assert sigma_of(duv) == pytest.approx(math.sqrt(14 / 3))
    assert sigma_of(torch.from_numpy(duv)) == pytest.approx(math.sqrt(14 / 3))
    with_nan = np.concatenate([duv, np.full((1, 4, 2), np.nan)])
    assert sigma_of(with_nan) == pytest.approx(math.sqrt(14 / 3))


@pytest.mark.parametrize("bad", [np.zeros((4, 2)), np.zeros((3, 4, 3)), np.zeros((3, 8)), torch.zeros(2, 2, 4, 2)])
def test_wrong_shapes(bad):
    with pytest.raises(ValueError):
        sigma_of(bad)
    with pytest.raises(ValueError):
        classify_motion(bad, 1.0)


def test_bad_values():
    with pytest.raises(ValueError):
        classify_motion(np.full((1, 4, 2), np.nan), 1.0)
    with pytest.raises(ValueError):
        classify_motion(np.zeros((1, 4, 2)), -1.0)
    with pytest.raises(ValueError):
        classify_motion(np.zeros((1, 4, 2)), 1.0, dominance=0.1)
    with pytest.raises(ValueError):
        sigma_of(np.full((2, 4, 2), np.nan))
    assert classify_motion(np.zeros((0, 4, 2)), 1.0).shape == (0,)


def make_table():
    labelled = [(c, H) for c, H in KNOWN if c != "static"] + [("static", translation(0, 0))] * 5
    duv = duv_of(*[H for _, H in labelled]).numpy().astype(np.float32)
    n = len(duv)
    bad = np.full((3, 4, 2), np.nan, np.float32)
    bad[0] = 500.0  # a finite but invalid row must be ignored too
    duv = np.concatenate([duv, bad])
    video = np.array(["a"] * 10 + ["b"] * (n - 10) + ["a", "b", "b"], dtype=object)
    valid = np.r_[np.ones(n, bool), np.zeros(3, bool)]
    return MotionTable(video, np.arange(n + 3), 1, duv, valid), [c for c, _ in labelled]


def test_distribution_counts_and_fractions():
    table, labels = make_table()
    stats = motion_distribution(table, sigma=1.0)
    assert stats.n == len(labels) and stats.n_invalid == 3 and stats.sigma == 1.0
    assert set(stats.counts) == set(MOTION_CLASSES)
    for c in MOTION_CLASSES:
        assert stats.counts[c] == labels.count(c)
    assert sum(stats.fractions.values()) == pytest.approx(1.0)
    assert stats.fractions["static"] == pytest.approx(5 / len(labels))
    assert set(stats.per_video) == {"a", "b"}
    assert sum(sum(v.values()) for v in stats.per_video.values()) == stats.n
    assert sum(stats.per_video["a"].values()) == 10


def test_distribution_sigma_from_valid_rows():
    table, _ = make_table()
    stats = motion_distribution(table)
    assert stats.sigma == pytest.approx(sigma_of(table.duv[table.valid]))
    assert sum(stats.counts.values()) == stats.n


def test_empty_distribution():
    t = MotionTable(np.array([], dtype=object), np.zeros(0, np.int64), 1, np.zeros((0, 4, 2)), np.zeros(0, bool))
    stats = motion_distribution(t)
    assert stats.n == 0 and all(v == 0.0 for v in stats.fractions.values())
    format_distribution(stats)


def test_format_distribution_is_markdown():
    table, labels = make_table()
    text = format_distribution(motion_distribution(table, sigma=1.0))
    lines = text.strip().splitlines()
    assert "| class | count | percent |" in lines
    rows = [ln for ln in lines if ln.startswith("| ") and not ln.startswith("| class")]
    assert [r.split("|")[1].strip() for r in rows] == list(MOTION_CLASSES)
    static = next(r for r in rows if r.startswith("| static "))
    assert f"{100 * 5 / len(labels):.2f} %" in static


def test_plot_is_a_png(tmp_path):
    table, _ = make_table()
    out = tmp_path / "sub" / "dist.png"
    plot_distribution(motion_distribution(table, sigma=1.0), out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert [p.name for p in out.parent.iterdir()] == ["dist.png"]  # no temp file left behind


def test_stats_to_dict_is_the_json_of_stats():
    from endomotion.evaluation.stats import MotionStats

    s = MotionStats(sigma=1.5, n=2, n_invalid=1, counts={"static": 2}, fractions={"static": 1.0}, per_video={"v": {}})
    assert s.to_dict() == {"sigma": 1.5, "n": 2, "counts": {"static": 2}, "fractions": {"static": 1.0}}


# -- err_px -----------------------------------------------------------------------------------------------

def err_table():
    """20 valid pairs: 10 at 0.3 px, 6 at 0.6 px, 4 at 2.5 px (the guided estimator's typical values), one
    valid pair of unknown err_px and two invalid rows (NaN err, and a finite 9 px one that must be ignored)."""
    err = np.r_[np.full(10, 0.3), np.full(6, 0.6), np.full(4, 2.5), np.nan, np.nan, 9.0].astype(np.float32)
    n = len(err)
    duv = np.zeros((n, 4, 2), np.float32)
    duv[:, :, 0] = np.arange(n)[:, None] % 5  # some motion, so sigma > 0
    valid = np.r_[np.ones(21, bool), np.zeros(2, bool)]
    duv[~valid] = np.nan
    return MotionTable(["a"] * n, np.arange(n), 5, duv, valid, err_px=err)


def test_err_px_summary_known_answer():
    from endomotion.evaluation.stats import ERR_PX_BINS, err_px_summary

    es = err_px_summary(err_table())
    known = np.r_[np.full(10, 0.3), np.full(6, 0.6), np.full(4, 2.5)].astype(np.float32).astype(np.float64)
    assert es.n == 20 and es.n_unknown == 1
    assert es.median == pytest.approx(np.median(known)) and es.median == pytest.approx(0.45, abs=1e-6)
    assert es.q90 == pytest.approx(np.quantile(known, 0.9)) and es.q90 == pytest.approx(2.5, abs=1e-6)
    assert es.above == pytest.approx(4 / 20) and es.threshold == 1.0
    assert len(es.counts) == len(ERR_PX_BINS) - 1 and sum(es.counts) == 20
    assert es.counts[int(np.searchsorted(ERR_PX_BINS, 2.5, side="right")) - 1] == 4
    assert es.to_dict() == {"n": 20, "n_unknown": 1, "median": pytest.approx(0.45, abs=1e-6),
                            "q90": pytest.approx(2.5, abs=1e-6), "above": pytest.approx(0.2), "threshold": 1.0}
    assert es.brief() == "err_px median 0.45, q90 2.50 px"


def test_err_px_summary_without_err_and_all_unknown():
    from endomotion.evaluation.stats import err_px_summary, format_err_px

    t = err_table()
    t.err_px = None
    assert err_px_summary(t) is None
    stats = motion_distribution(t)
    assert stats.err_px is None and "err_px" not in stats.to_dict() and "err_px" not in format_distribution(stats)
    t.err_px = np.full(len(t), np.nan, np.float32)
    es = err_px_summary(t)
    assert es.n == 0 and es.n_unknown == 21 and math.isnan(es.median) and es.above == 0.0
    assert es.to_dict()["median"] is None and es.brief() == "err_px unknown"
    assert "no known values" in format_err_px(es)


def test_distribution_carries_err_px():
    stats = motion_distribution(err_table())
    assert stats.err_px is not None and stats.err_px.n == 20
    d = stats.to_dict()
    assert d["err_px"]["above"] == pytest.approx(0.2)
    import json
    json.dumps(d, allow_nan=False)  # strict JSON (stats --json)
    text = format_distribution(stats)
    assert text.rstrip().splitlines()[-1] == "err_px median 0.45 px, q90 2.50 px, 20.0 % of 20 pairs above 1 px (1 unknown)"


def test_stats_plots_write_the_err_px_histogram_beside_the_chart(tmp_path):
    from endomotion.evaluation.stats import err_px_plot_path, plot_err_px, write_stats_plots

    out = tmp_path / "sub" / "motion_stats.png"
    paths = write_stats_plots(motion_distribution(err_table()), out, title="m.parquet")
    assert paths == [out, tmp_path / "sub" / "motion_stats_err_px.png"] == [out, err_px_plot_path(out)]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in out.parent.iterdir()) == ["motion_stats.png", "motion_stats_err_px.png"]

    t = err_table()
    t.err_px = None
    other = tmp_path / "plain" / "dist.png"
    assert write_stats_plots(motion_distribution(t), other) == [other]  # no err_px: the chart only, as before
    assert [p.name for p in other.parent.iterdir()] == ["dist.png"]

    t.err_px = np.full(len(t), np.nan, np.float32)  # all unknown: still a (labelled, empty) histogram
    from endomotion.evaluation.stats import err_px_summary
    plot_err_px(err_px_summary(t), tmp_path / "empty.png")
    assert (tmp_path / "empty.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
