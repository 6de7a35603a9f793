"""ServoController: deadband (static label, err_px), watchdog, saturation."""

from __future__ import annotations

import numpy as np
import pytest

from endomotion.servo import HomographyServo, Intrinsics, ServoController, Twist, saturate

LAW = HomographyServo(Intrinsics.from_hfov(70.0), gain=1.0, depth=0.08)


def pan(k: float) -> np.ndarray:
    d = np.zeros((4, 2))
    d[:, 0] = k
    return d


def make(**kw) -> ServoController:
    return ServoController(LAW, **{"sigma": 1.0, "timeout_s": 0.5, **kw})


def test_static_is_deadbanded():
    c = make()
    assert c.update(pan(0.5), now=0.0).is_zero()         # 0.5 px < σ = 1 px
    assert c.reason == "static" and c.label == "static"
    assert c.command(0.1).is_zero() and c.reason == "static"
    tw = c.update(pan(5.0), now=0.2)
    assert not tw.is_zero() and c.label == "right" and c.reason == "ok"
    assert np.allclose(tw.vector, LAW.twist_from_duv(pan(5.0)).vector)


def test_low_confidence_is_deadbanded():
    c = make(max_err_px=2.0)
    assert not c.update(pan(5.0), now=0.0, err_px=1.5).is_zero()
    assert c.update(pan(5.0), now=0.1, err_px=2.5).is_zero() and c.reason == "low_confidence"
    assert c.update(pan(5.0), now=0.2, err_px=float("nan")).is_zero()        # unknown: fail safe
    assert not c.update(pan(5.0), now=0.3).is_zero()                          # no confidence given
    assert not make().update(pan(5.0), now=0.0, err_px=50.0).is_zero()        # max_err_px None: ignored


def test_invalid_prediction_gives_zero():
    c = make()
    bad = pan(5.0)
    bad[0, 0] = np.nan
    assert c.update(bad, now=0.0).is_zero() and c.reason == "invalid"
    assert c.update(np.zeros((3, 2)), now=0.0).is_zero() and c.reason == "invalid"


def test_watchdog():
    c = make()
    assert c.command(0.0).is_zero() and c.reason == "no_prediction"
    tw = c.update(pan(5.0), now=1.0)
    assert np.allclose(c.command(1.0).vector, tw.vector)
    assert np.allclose(c.command(1.5).vector, tw.vector)                      # exactly timeout_s old: still on
    assert c.command(1.51).is_zero() and c.reason == "timeout"
    c.update(pan(5.0), now=2.0)                                               # a new prediction re-arms it
    assert not c.command(2.1).is_zero() and c.reason == "ok"
    c.reset()
    assert c.command(2.1).is_zero() and c.reason == "no_prediction"


def test_saturation_keeps_direction():
    free = LAW.twist_from_duv(pan(40.0))
    c = make(max_v=0.001, max_w=0.05)
    tw = c.update(pan(40.0), now=0.0)
    assert np.linalg.norm(tw.v) <= 0.001 + 1e-12 and np.linalg.norm(tw.w) <= 0.05 + 1e-12
    assert np.linalg.norm(tw.v) == pytest.approx(0.001) or np.linalg.norm(tw.w) == pytest.approx(0.05)
    nz = np.abs(free.vector) > 1e-12
    k = tw.vector[nz] / free.vector[nz]
    assert np.allclose(k, k[0]) and 0 < k[0] < 1                              # one scale factor for all six
    assert saturate(free, None, None) is free
    small = Twist([1e-4, 0, 0], [0, 1e-3, 0])
    assert saturate(small, 0.01, 0.1) is small


def test_bad_options():
    with pytest.raises(ValueError):
        make(timeout_s=0.0)
    with pytest.raises(ValueError):
        make(max_v=-1.0)
    with pytest.raises(ValueError):
        make(sigma=float("nan"))



def test_a_degenerate_motion_is_a_zero_twist_not_an_exception():
    """All four corners sent onto the image centre: no homography. The controller answers zero ("invalid"), and
    the watchdog does not keep sending the previous twist."""
    c = make()
    assert not c.update(pan(5.0), now=0.0).is_zero()
    h, w = LAW.intrinsics.size
    corners = np.array([[0, 0], [w - 1, 0], [w - 1, h - 1], [0, h - 1]], float)
    collapsed = np.array([(w - 1) / 2, (h - 1) / 2]) - corners
    assert c.update(collapsed, now=0.1).is_zero() and c.reason in ("invalid", "static")
    assert c.command(0.2).is_zero()


def test_a_precomputed_label_and_homography_give_the_same_twist():
    import torch

    from endomotion.geometry import duv_to_homography

    d = pan(5.0)
    d[1, 1] = 2.0
    H = duv_to_homography(torch.from_numpy(d)[None], (240, 320))[0].numpy()
    a, b = make(), make()
    assert np.allclose(a.update(d, now=0.0).vector, b.update(d, now=0.0, static=False, homography=H).vector)
    assert b.update(d, now=0.1, static=True, homography=H).is_zero() and b.reason == "static"
