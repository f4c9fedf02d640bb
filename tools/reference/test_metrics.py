"""Hand-computed checks of metrics.py; numpy only. Run: ``python3 tools/reference/test_metrics.py``."""

import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import metrics  # noqa: E402


def close(a, b, tol=1e-12):
    assert abs(a - b) <= tol, (a, b)


def straight(vx, vy, t=30, x0=0.0, y0=0.0):
    k = np.arange(1, t + 1, dtype=np.float64)
    return np.stack([x0 + vx * k, y0 + vy * k], 1)


def test_single_mode():
    gt = straight(1.0, 0.0)  # (1, 0) ... (30, 0)
    pred = (gt + np.array([0.0, 3.0]))[None]  # 3 m to the left everywhere
    m = metrics.scene_metrics(pred, gt)
    close(m["minFDE1"], 3.0)
    close(m["minADE1"], 3.0)
    close(m["MR1"], 1.0)
    close(m["minFDE6"], 3.0)  # only one mode available


def test_best_of_k_uses_min_fde_mode_ade():
    gt = np.zeros((30, 2))
    modes = np.zeros((6, 30, 2))
    # mode 0: 4 m off at the end only -> FDE 4, ADE 4/30
    modes[0, -1] = [4.0, 0.0]
    # mode 1: 1 m off everywhere -> FDE 1, ADE 1
    modes[1, :, 1] = 1.0
    # mode 2: 0.5 m off at the end, 10 m off at t = 0 -> FDE 0.5, ADE (10 + 0.5) / 30
    modes[2, -1] = [0.0, 0.5]
    modes[2, 0] = [10.0, 0.0]
    # modes 3..5: far away
    modes[3:] = 100.0
    m = metrics.scene_metrics(modes, gt)
    close(m["minFDE1"], 4.0)
    close(m["minADE1"], 4.0 / 30)
    close(m["MR1"], 1.0)
    close(m["minFDE6"], 0.5)
    close(m["minADE6"], 10.5 / 30)  # ADE of the min-FDE mode, not the min ADE (that would be 4/30)
    close(m["MR6"], 0.0)


def test_miss_threshold_is_strict():
    gt = np.zeros((30, 2))
    pred = np.zeros((1, 30, 2))
    pred[0, -1] = [2.0, 0.0]  # exactly 2 m: not a miss
    close(metrics.scene_metrics(pred, gt)["MR1"], 0.0)
    pred[0, -1] = [1.2, 1.6000001]  # just above 2 m (3-4-5 triangle scaled by 0.4)
    close(metrics.scene_metrics(pred, gt)["MR1"], 1.0)


def test_aggregate_means():
    gt = np.zeros((30, 2))
    a = np.zeros((1, 30, 2))
    b = np.zeros((1, 30, 2))
    b[0, :, 0] = 3.0
    agg = metrics.evaluate([a, b], [gt, gt])
    close(agg["minFDE1"], 1.5)
    close(agg["minADE1"], 1.5)
    close(agg["MR1"], 0.5)
    assert agg["scenes"] == 2
    assert list(agg)[:6] == ["minADE1", "minFDE1", "MR1", "minADE6", "minFDE6", "MR6"]


def test_constant_velocity_full_history():
    frames = np.arange(20)
    # accelerating: x = t^2 / 10; v = (p19 - p14) / 5 = (36.1 - 19.6) / 5 = 3.3 m per frame
    xy = np.stack([frames**2 / 10.0, np.full(20, 2.0)], 1)
    cv = metrics.constant_velocity(xy, frames)
    assert cv.shape == (1, 30, 2)
    close(cv[0, 0, 0], 36.1 + 3.3, 1e-9)
    close(cv[0, 29, 0], 36.1 + 30 * 3.3, 1e-9)
    close(cv[0, 29, 1], 2.0)


def test_constant_velocity_missing_frames():
    # frame 14 missing: the earliest observed frame in 14..18 is 16: v = (19 - 16.5) / 3 m per frame along y
    frames = np.array([10, 12, 16, 19])
    xy = np.array([[0.0, 10.0], [0.0, 12.0], [0.0, 16.5], [0.0, 19.0]])
    cv = metrics.constant_velocity(xy, frames)
    close(cv[0, 4, 1], 19.0 + 5.0 * 2.5 / 3.0, 1e-12)
    # only 17 and 18 in the window: earliest is 17, v = (p19 - p17) / 2
    frames = np.array([17, 18, 19])
    xy = np.array([[0.0, 0.0], [5.0, 0.0], [4.0, 0.0]])
    cv = metrics.constant_velocity(xy, frames)
    close(cv[0, 0, 0], 4.0 + 2.0)
    # single point: stays put
    cv = metrics.constant_velocity(np.array([[7.0, -3.0]]), np.array([19]))
    assert np.all(cv[0] == np.array([7.0, -3.0]))


def test_rejects_bad_input():
    try:
        metrics.constant_velocity(np.zeros((2, 2)), np.array([3, 4]))
    except ValueError:
        pass
    else:
        raise AssertionError("a target without frame 19 must be rejected")
    try:
        metrics.scene_metrics(np.zeros((6, 30, 2)), np.zeros((29, 2)))
    except ValueError:
        pass
    else:
        raise AssertionError("mismatched horizons must be rejected")


def test_ensemble_combinations():
    import ensemble

    # three straight modes ending at x = 0, 1 and 10 m; probabilities 0.5, 0.3, 0.2
    t = np.stack([straight(e / 30.0, 0.0) for e in (0.0, 1.0, 10.0)])
    p = np.array([0.5, 0.3, 0.2])
    # r = 2: mode 1 lies within 2 m of mode 0, so the picks are 0 and 2; with r = 0.5 they are 0 and 1
    assert ensemble.nms(t, p, 2, 2.0) == [0, 2]
    assert ensemble.nms(t, p, 2, 0.5) == [0, 1]
    # nms filled up past the radius: all three within 20 m of each other, k = 2 -> the two most probable
    assert ensemble.nms(t, p, 2, 20.0) == [0, 1]
    # cluster without iterations: centres 0 and 2, mode 1 nearest to centre 0 -> masses 0.8 and 0.2
    c, w = ensemble.cluster(t, p, 2, 2.0, 0)
    close(float(w[0]), 0.8)
    close(float(w[1]), 0.2)
    close(float(c[0, -1, 0]), 0.0)
    # one k-means round: centre 0 moves to the weighted mean of its modes' endpoints (0.5 * 0 + 0.3 * 1) / 0.8
    c, w = ensemble.cluster(t, p, 2, 2.0, 1)
    close(float(c[0, -1, 0]), 0.375)
    close(float(c[1, -1, 0]), 10.0)
    # match: the second member's modes are the first's in reverse order, shifted 1 m in y: matched back to the
    # first's order, the average is 0.5 m off in y and the probabilities are averaged pairwise
    t2 = t[::-1] + np.array([0.0, 1.0])
    p2 = np.array([0.1, 0.6, 0.3])
    m, q = ensemble.match([(t, p), (t2, p2)])
    assert np.allclose(m, t + np.array([0.0, 0.5]))
    assert np.allclose(q, [(0.5 + 0.3) / 2, (0.3 + 0.6) / 2, (0.2 + 0.1) / 2])


if __name__ == "__main__":
    tests = [v for k, v in sorted(globals().items()) if k.startswith("test_") and callable(v)]
    for t in tests:
        t()
        print(f"ok  {t.__name__}")
    print(f"{len(tests)} tests passed")
