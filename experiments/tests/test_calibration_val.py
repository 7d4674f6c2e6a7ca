"""experiments/jaad/calibration_val.py: the leave-one-clip-out comparison of calibration maps on val."""
import numpy as np
import pytest

from labkit import load_script


@pytest.fixture(scope="module")
def cv():
    return load_script("experiments/jaad/calibration_val.py")


def _windows(seed: int = 0, clips: int = 12, per_clip: int = 40):
    """Logits whose labels are drawn from sigmoid(2 * logit - 1), windows starting every 2 frames."""
    rng = np.random.default_rng(seed)
    n = clips * per_clip
    score = rng.normal(0, 1.5, n)
    target = (rng.random(n) < 1 / (1 + np.exp(-(2 * score - 1)))).astype(np.int64)
    clip = np.repeat(np.arange(clips), per_clip)
    start = np.tile(np.arange(per_clip) * 2, clips)
    return score, target, clip, start


def test_a_clips_probabilities_come_from_a_map_that_did_not_see_its_labels(cv):
    score, target, clip, start = _windows()
    fit_on = start % 16 == 0
    p = cv.loco_probabilities(score, target, clip, fit_on)
    flipped = target.copy()
    flipped[clip == 3] = 1 - flipped[clip == 3]
    q = cv.loco_probabilities(score, flipped, clip, fit_on)
    np.testing.assert_array_equal(p[clip == 3], q[clip == 3])  # its own labels moved nothing of its own
    assert not np.allclose(p[clip != 3], q[clip != 3])  # while every other clip's map saw them
    assert np.all(np.diff(p[clip == 0][np.argsort(score[clip == 0])]) >= 0)  # a map is monotone


def test_the_leave_one_clip_out_map_undoes_a_miscalibration_the_identity_map_keeps(cv):
    score, target, clip, start = _windows(clips=40, per_clip=64)
    loco = cv.leave_one_clip_out(score, target, clip, start, train_map=(1.0, 0.0))
    assert loco["platt_train"] == loco["network"]  # the identity map is the network's own probabilities
    assert loco["platt_val_loco"] < loco["network"] - 0.05
    assert loco["platt_val_loco"] < 2 * loco["floor"]  # near what the windows' number alone costs
    right = cv.leave_one_clip_out(score, target, clip, start, train_map=(2.0, -1.0))  # the true map
    assert right["platt_train"] < loco["network"] - 0.05


def test_the_shift_alone_is_found_and_the_prior_correction_undoes_a_class_weight(cv):
    rng = np.random.default_rng(1)
    x = rng.normal(0, 1.5, 4000)
    y = (rng.random(4000) < 1 / (1 + np.exp(-(x - 1.2)))).astype(np.int64)
    y[:50] = -1  # unknown targets are left out of the fit
    a, b = cv.fit_shift(x, y)
    assert a == 1.0 and b == pytest.approx(-1.2, abs=0.1)
    score, target, clip, start = _windows(clips=40, per_clip=64)  # labels from sigmoid(2 * score - 1)
    weighted = 2 * score - 1 + np.log(4.0)  # the true logits shifted as a BCE with pos_weight 4 shifts them
    loco = cv.leave_one_clip_out(weighted, target, clip, start, train_map=(1.0, 0.0), pos_weight=4.0)
    assert loco["prior_correction"] < loco["network"] - 0.05  # less log 4: the true logits again
    assert loco["shift_val_loco"] < loco["network"] - 0.05
    unweighted = cv.leave_one_clip_out(score, target, clip, start, train_map=(1.0, 0.0))
    assert unweighted["prior_correction"] == unweighted["network"]  # pos_weight 1: nothing to correct
