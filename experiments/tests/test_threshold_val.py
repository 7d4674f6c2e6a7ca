"""experiments/jaad/threshold_val.py: the row of one model's val scores."""
import numpy as np
import pytest

from labkit import load_script


def test_a_row_gives_the_best_threshold_f1_at_half_and_what_lies_between():
    tv = load_script("experiments/jaad/threshold_val.py")
    fc = np.array([[1, 1], [0, 1], [0, 0], [0, 0]])  # window targets 1, 1, 0, 0
    prob = np.array([[0.9, 0.9], [0.4, 0.4], [0.3, 0.3], [0.1, 0.1]])
    cells = [c.strip() for c in tv.row("m", "no (raw)", fc, prob).strip("| \n").split("|")]
    # at p >= 0.4 both crossing windows and nothing else: F1 1; at 0.5 one of two: F1 2/3
    assert cells[3:10] == ["1.000", "0.400", "0.500", "0.667", "+0.333", "0.250", "1.00"]
    # per step: the first window's 2 crossing steps and the second's 1, at p >= 0.4 all 3 and no other
    assert float(cells[10]) == pytest.approx(0.4) and cells[11] == "1.000"
