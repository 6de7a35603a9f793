"""The hold-out check: scoring against the truth and the PASS/FAIL criteria on fabricated tables, and one small
run end to end (one 2 s video per category, SIFT and ORB)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from endomotion.errors import UsageError
from endomotion.evaluation.holdout import (
    SHARED_TEXTURES,
    HoldoutConfig,
    check_criteria,
    holdout_videos,
    run_holdout,
    score_table,
)
from endomotion.io.motion_table import MotionTable


def _table(videos, frames, duv, valid=None) -> MotionTable:
    return MotionTable(np.array(videos, dtype=object), np.array(frames, np.int64), 5,
                       np.asarray(duv, np.float32), None if valid is None else np.array(valid), {})


def test_score_table_counts_missing_and_invalid_pairs():
    truth = _table(["a"] * 4 + ["b"] * 2, [0, 1, 2, 3, 0, 1], np.zeros((6, 4, 2)))
    duv = np.zeros((5, 4, 2))
    duv[1] += [3.0, 4.0]  # a/1: 5 px at every corner
    duv[2] += [0.0, 1.0]  # a/2: 1 px
    est = _table(["a", "a", "a", "a", "b"], [0, 1, 2, 3, 0], duv, [True, True, True, False, True])
    s = score_table(est, truth, 5, {"a": "easy", "b": "flap"})
    assert s["a"]["pairs"] == 4 and s["a"]["invalid"] == 1 and s["a"]["category"] == "easy"
    assert s["a"]["mean"] == pytest.approx(2.0) and s["a"]["p90"] == pytest.approx(np.quantile([0, 5, 1], 0.9))
    assert s["b"]["pairs"] == 2 and s["b"]["invalid"] == 1  # b/1 is missing from the table: invalid
    assert s["b"]["mean"] == 0.0


def _res(per: dict[str, dict[str, tuple]], walls: dict[str, float]) -> dict:
    ests = {}
    for name, vids in per.items():
        ests[name] = {"label": name, "wall_s": walls[name], "wall_ratio": walls[name] / walls["sift"],
                      "videos": {v: {"category": v.split("_")[0], "pairs": 10, "invalid": inv, "mean": m, "p90": q}
                                 for v, (m, q, inv) in vids.items()}}
    return {"estimators": ests}


def test_criteria_pass_and_each_failure():
    good = {"easy_00": (0.5, 0.9, 0), "texture_00": (0.9, 1.5, 0), "flap_00": (4.0, 6.0, 0)}
    feats = {"easy_00": (0.2, 0.3, 0), "texture_00": (0.2, 0.3, 0), "flap_00": (12.0, 30.0, 0)}
    orb = dict(feats, flap_00=(10.0, 8.0, 0))
    res = _res({"deep": good, "sift": feats, "orb": orb}, {"deep": 1.4, "sift": 1.0, "orb": 0.8})
    crit = check_criteria(res, "deep")
    assert [c["passed"] for c in crit] == [True] * 5, crit
    assert "8.00" in crit[2]["detail"]  # compared with the best feature estimator's p90 (orb's 8 < sift's 30)

    def fails(**change) -> list[bool]:
        d = dict(good)
        d.update(change.get("videos", {}))
        r = _res({"deep": d, "sift": feats, "orb": orb}, {"deep": change.get("wall", 1.4), "sift": 1.0, "orb": 0.8})
        return [not c["passed"] for c in check_criteria(r, "deep")]

    assert fails(videos={"texture_00": (1.1, 1.5, 0)}) == [True, False, False, False, False]
    assert fails(videos={"flap_00": (5.5, 6.0, 0)}) == [False, True, False, False, False]
    assert fails(videos={"flap_00": (4.0, 8.5, 0)}) == [False, False, True, False, False]
    assert fails(videos={"easy_00": (0.5, 0.9, 2)}) == [False, False, False, True, False]
    assert fails(wall=1.6) == [False, False, False, False, True]
    assert fails(videos={"easy_00": (None, None, 10)})[0]  # no valid pair: no mean, a failure
    with pytest.raises(UsageError):
        check_criteria(res, "magsac")


def test_holdout_videos_one_texture_each():
    cfg = HoldoutConfig(easy=2, textures=["a.jpg", "b.jpg"], flap_videos=3, flap_textures=["c.jpg"])
    v = holdout_videos(cfg)
    assert [s["category"] for s in v] == ["easy", "easy", "texture", "texture", "flap", "flap", "flap"]
    assert [s["texture"] for s in v] == [None, None, "a.jpg", "b.jpg", None, "c.jpg", None]
    assert [s["flap"] for s in v] == [0.0] * 4 + [0.3] * 3
    assert HoldoutConfig().digest() != HoldoutConfig(flap=0.2).digest()


TEXTURE = SHARED_TEXTURES / "davinci_chole_45.jpg"


@pytest.mark.skipif(not TEXTURE.is_file(), reason=f"texture image not found at {TEXTURE} (../shared/data)")
def test_holdout_end_to_end(tmp_path: Path):
    cfg = HoldoutConfig(easy=1, textures=[str(TEXTURE)], flap_videos=1, seconds=2.0, size=(360, 640))
    res = run_holdout(tmp_path, ["sift", "orb"], cfg, out=tmp_path / "out", check="orb")
    on_disk = json.loads((tmp_path / "out" / "results.json").read_text())  # strict JSON
    assert on_disk["check"]["estimator"] == "orb" and len(on_disk["check"]["criteria"]) == 5
    assert set(res["estimators"]) == {"sift", "orb"}
    sift = res["estimators"]["sift"]
    assert sift["wall_ratio"] == 1.0 and sift["wall_s"] > 0
    assert {v: s["category"] for v, s in sift["videos"].items()} == {"easy_00": "easy", "texture_00": "texture",
                                                                     "flap_00": "flap"}
    assert all(s["pairs"] == 45 for s in sift["videos"].values())
    assert sift["videos"]["texture_00"]["mean"] < 1.5  # real texture: the features are accurate
    table = (tmp_path / "out" / "table.md").read_text()
    assert "flap_00" in table and "overall:" in table
    db = Path(res["db"])
    stamp = (db / "truth.parquet").stat().st_mtime_ns
    run_holdout(tmp_path, ["orb"], cfg)  # same options: the videos and the frame store are reused
    assert (db / "truth.parquet").stat().st_mtime_ns == stamp
