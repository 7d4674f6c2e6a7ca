"""experiments/jaad/cv_blend.py: the weighted average of two standardised logits."""
import numpy as np

from model.evaluation import metrics as M
from labkit import load_script


def test_the_blend_weighs_standardised_logits():
    cb = load_script("experiments/jaad/cv_blend.py")
    y = np.array([1, 1, 0, 0, 1, 0])
    network = np.array([3.0, -1.0, 0.0, -2.0, 1.0, 2.0])  # ranks one positive low and one negative high
    regression = np.array([0.1, 0.3, -0.1, 0.2, -0.2, -0.3])  # a tenth of the scale, other mistakes
    assert np.array_equal(np.argsort(cb.blend(network, regression, 1.0)), np.argsort(network))
    assert np.array_equal(np.argsort(cb.blend(network, regression, 0.0)), np.argsort(regression))
    half = cb.blend(network, regression, 0.5)
    np.testing.assert_allclose(half, 0.5 * network / network.std() + 0.5 * regression / regression.std())
    # the regression's small scale does not drown it: the average ranks better than either alone here
    assert M.roc_auc(y, half) > max(M.roc_auc(y, network), M.roc_auc(y, regression))
