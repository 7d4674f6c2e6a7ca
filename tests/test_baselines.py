"""Baselines on synthetic straight-line tracks; logistic regression against sklearn."""
import numpy as np
import pytest
from sklearn.linear_model import LogisticRegression as SkLogistic

from model.evaluation import baselines as B
from model.windows.cut import WindowSpec, Windows


def straight_tracks(n=5, m=16, h=30, seed=0):
    """Boxes moving at a constant velocity per window: obs (n, m, 4), future (n, h, 4)."""
    rng = np.random.default_rng(seed)
    start = rng.uniform(100, 800, (n, 1, 4))
    start[..., 2:] = start[..., :2] + rng.uniform(30, 100, (n, 1, 2))
    v = rng.uniform(-5, 5, (n, 1, 4))
    t = np.arange(m + h, dtype=np.float64)[None, :, None]
    track = start + v * t
    return track[:, :m], track[:, m:]


def make_windows(obs, fut, crossing, groups=None, attributes=None):
    n, m = obs.shape[:2]
    groups = groups or {g: np.zeros((n, m, 1), np.float32) for g in ("behaviour", "scene", "ego", "appearance")}
    return Windows(
        spec=WindowSpec(obs_len=m, horizon=fut.shape[1], stride=m),
        obs_boxes=obs.astype(np.float32), future_boxes=fut.astype(np.float32), groups=groups,
        attributes=np.zeros((n, 0), np.float32) if attributes is None else attributes,
        obs_crossing=np.zeros((n, m), np.int8), future_crossing=crossing.astype(np.int8),
        image_size=np.tile([1920, 1080], (n, 1)), intention=np.full(n, np.nan, np.float32),
        shard=[f"s{i}" for i in range(n)], clip=[f"c{i}" for i in range(n)], ped_id=[f"p{i}" for i in range(n)],
        start=np.zeros(n, np.int64), first_frame=np.arange(n, dtype=np.int64),
    )


def test_constant_velocity_and_linear_regression_are_exact_on_straight_lines():
    obs, fut = straight_tracks()
    np.testing.assert_allclose(B.constant_velocity(obs, 30), fut, atol=1e-9)
    np.testing.assert_allclose(B.linear_regression(obs, 30), fut, atol=1e-9)


def test_stationary_repeats_the_last_box():
    obs, fut = straight_tracks()
    got = B.stationary(obs, 7)
    assert got.shape == (5, 7, 4)
    np.testing.assert_array_equal(got, np.repeat(obs[:, -1:], 7, axis=1))


def test_constant_velocity_differs_from_regression_on_a_curve():
    t = np.arange(16, dtype=np.float64)
    x = t**2  # accelerating: mean velocity over the window is 15, last-step fit differs
    obs = np.stack([x, x, x + 10, x + 10], -1)[None]
    cv, lr = B.constant_velocity(obs, 1), B.linear_regression(obs, 1)
    assert cv[0, 0, 0] == pytest.approx(225 + 15)
    assert lr[0, 0, 0] == pytest.approx(np.polyval(np.polyfit(t, x, 1), 16))
    assert cv[0, 0, 0] != pytest.approx(lr[0, 0, 0])


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"\(N, m >= 1, 4\), got \(3, 4\)"):
        B.constant_velocity(np.zeros((3, 4)), 5)
    with pytest.raises(ValueError, match="unknown baseline 'kalman'"):
        B.check_names(["kalman"])
    assert B.check_names([]) == B.BASELINES


def test_logistic_regression_matches_sklearn():
    rng = np.random.default_rng(1)
    x = rng.normal(size=(400, 6))
    y = (x @ np.array([1.5, -2.0, 0.5, 0.0, 0.0, 1.0]) + 0.3 + rng.normal(size=400) > 0).astype(float)
    ours = B.LogisticRegression(c=1.0).fit(x, y)
    ref = SkLogistic(C=1.0, tol=1e-12, max_iter=10_000).fit(x, y)
    np.testing.assert_allclose(ours.coef, ref.coef_[0], atol=1e-5)
    assert ours.intercept == pytest.approx(ref.intercept_[0], abs=1e-5)
    np.testing.assert_allclose(ours.predict_proba(x), ref.predict_proba(x)[:, 1], atol=1e-6)


def test_intention_baselines_fit_on_train_and_predict_per_step():
    rng = np.random.default_rng(2)
    n, m, h = 200, 16, 15
    obs, fut = straight_tracks(n, m, h, seed=3)
    walking = rng.integers(0, 2, n)  # the crossing pedestrians are the walking ones
    behaviour = np.zeros((n, m, 2), np.float32)
    behaviour[:, :, 0] = walking[:, None]
    behaviour[:, :, 1] = rng.integers(0, 3, (n, m))  # noise column
    groups = {"behaviour": behaviour, "scene": np.zeros((n, m, 1), np.float32),
              "ego": rng.normal(size=(n, m, 1)).astype(np.float32), "appearance": np.zeros((n, m, 0), np.float32)}
    crossing = np.repeat(walking[:, None], h, axis=1)
    crossing[:5] = -1  # unknown targets are left out of the fit
    w = make_windows(obs, fut, crossing, groups=groups)
    train, test = w.subset(range(150)), w.subset(range(150, n))
    logistic = B.LogisticIntention().fit(train)
    p = logistic.predict(test)
    assert p.shape == (50, h) and np.all(p[:, 0:1] == p)
    assert ((p[:, 0] > 0.5) == walking[150:].astype(bool)).mean() > 0.95
    majority = B.MajorityClass().fit(train)
    expected = 1.0 if (crossing[:150][crossing[:150] != -1] == 1).mean() > 0.5 else 0.0
    np.testing.assert_array_equal(majority.predict(test), np.full((50, h), expected))


def test_the_observable_regression_reads_ego_and_boxes_never_the_annotated_groups():
    rng = np.random.default_rng(4)
    n, m, h = 200, 16, 15
    obs, fut = straight_tracks(n, m, h, seed=5)
    near_road = (obs[:, -1, 0] + obs[:, -1, 2]) / 2 > 450  # crossing follows where the last box is
    walking = rng.integers(0, 2, n)
    groups = {"behaviour": np.repeat(walking[:, None, None], m, axis=1).astype(np.float32),
              "scene": np.zeros((n, m, 1), np.float32), "ego": rng.normal(size=(n, m, 1)).astype(np.float32),
              "appearance": np.zeros((n, m, 0), np.float32)}
    by_box = make_windows(obs, fut, np.repeat(near_road[:, None], h, axis=1), groups=groups,
                          attributes=rng.normal(size=(n, 3)).astype(np.float32))
    seen = B.LogisticIntention(inputs="observable").fit(by_box.subset(range(150))).predict(by_box.subset(range(150, n)))
    assert ((seen[:, 0] > 0.5) == near_road[150:]).mean() > 0.9
    # its features are the same whatever the annotated groups and attributes say
    blanked = {**groups, "behaviour": 1 - groups["behaviour"], "scene": groups["scene"] + 1}
    other = make_windows(obs, fut, np.zeros((n, h)), groups=blanked, attributes=np.zeros((n, 3), np.float32))
    encoder = B.ContextEncoder(inputs="observable")
    np.testing.assert_array_equal(encoder.raw(by_box), encoder.raw(other))
    assert not np.array_equal(B.ContextEncoder().raw(by_box), B.ContextEncoder().raw(other))
    assert B.INTENTION_INPUTS["logistic_regression_observable"] == "observable"
    with pytest.raises(ValueError, match="expected one of .*got 'boxes'"):
        B.ContextEncoder(inputs="boxes")


def test_intention_baselines_refuse_unusable_train_splits():
    obs, fut = straight_tracks(4, 16, 5)
    one_class = make_windows(obs, fut, np.zeros((4, 5)))
    with pytest.raises(ValueError, match="one class only"):
        B.LogisticIntention().fit(one_class)
    with pytest.raises(ValueError, match="no known crossing target"):
        B.MajorityClass().fit(make_windows(obs, fut, -np.ones((4, 5))))
