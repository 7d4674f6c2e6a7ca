"""experiments/jaad/summary.py: the 1.5 s model as mean [min, max] over its seed files, judged on the mean."""
import json

import pytest
from labkit import load_script

summary = load_script("experiments/jaad/summary.py")

SETS = ("0.5s", "1.0s", "1.5s")


def row(method, s, ade, *, n=100, source="baseline", f1=0.3):
    return {"decoding": "deterministic", "source": source, "method": method, "window_set": s, "n_windows": n,
            "inputs": "annotated" if source == "checkpoint" else "observable", "threshold": 0.5,
            "trajectory": {"ADE": ade, "FDE": 2 * ade},
            "intention": {"per_step": {k: f1 for k in ("f1", "balanced_accuracy", "roc_auc", "average_precision",
                                                        "positive_rate")},
                          "per_window": {"f1": f1, "positive_rate": f1}}}


def write(path, model_ade, *, cv_ade=20.0, n=100, f1=0.3):
    """An evaluate JSON with constant velocity, the two intention baselines and the model at every window set."""
    results = []
    for s in SETS:
        results += [row("constant_velocity", s, cv_ade, n=n), row("majority_class", s, cv_ade, n=n),
                    row("logistic_regression", s, cv_ade, n=n),
                    row("ptinet", s, model_ade, n=n, source="checkpoint", f1=f1)]
    path.write_text(json.dumps({"results": results}), encoding="utf-8")


def test_seeds_give_mean_min_max_and_the_change_of_the_mean(tmp_path):
    for stem in ("eval", "val"):
        write(tmp_path / f"{stem}_default_ptinet.json", 10.0, f1=0.2)
        write(tmp_path / f"{stem}_default_s1_ptinet.json", 12.0, f1=0.4)
        write(tmp_path / f"{stem}_default_s2_ptinet.json", 14.0, f1=0.3)
    table = "\n".join(summary.trajectory(tmp_path))
    assert "| default | model | annotated | 3 seeds: 0, 1, 2 | 12.00 [10.00, 14.00] (-40.0 %) |" in table
    assert "| default | constant_velocity | observable |  | 20.00 |" in table  # the same in every seed's file
    intention = "\n".join(summary.intention(tmp_path))
    assert "| 3 seeds: 0, 1, 2 | 0.500 | 0.300 [0.200, 0.400] |" in intention


def test_an_alternative_is_chosen_against_the_mean_of_the_seeds(tmp_path):
    write(tmp_path / "eval_default_ptinet.json", 10.0)
    write(tmp_path / "val_default_ptinet.json", 10.0)
    write(tmp_path / "val_default_s1_ptinet.json", 12.0)  # mean 11: the alternative's 10.5 is below it
    for run in ("h05", "lh"):
        write(tmp_path / f"eval_default_{run}_ptinet.json", 9.0)
        write(tmp_path / f"val_default_{run}_ptinet.json", 10.5 if run == "h05" else 11.5)
    assert summary.chosen(tmp_path, "default") == [("h05", "trained for 0.5 s", "0.5s")]
    val = "\n".join(summary.validation(tmp_path))
    assert "| default | 0.5s | trained for 0.5 s | 1 seed: 0 | 10.50 (-4.5 %) |" in val
    assert "val ADE at 0.5s: 1 seed against the mean of 2" in val


def test_an_alternative_with_seeds_is_chosen_and_shown_on_the_mean_of_its_seeds(tmp_path):
    write(tmp_path / "eval_ptinet70_ptinet.json", 10.0)
    write(tmp_path / "val_ptinet70_ptinet.json", 11.0)
    write(tmp_path / "eval_ptinet70_h05_ptinet.json", 8.0)
    write(tmp_path / "eval_ptinet70_h05_s1_ptinet.json", 9.0)
    write(tmp_path / "val_ptinet70_h05_ptinet.json", 10.0)  # seed 0 alone is below 11; the mean, 11.5, is not
    write(tmp_path / "val_ptinet70_h05_s1_ptinet.json", 13.0)
    assert summary.chosen(tmp_path, "ptinet70") == []
    val = "\n".join(summary.validation(tmp_path))
    assert "| ptinet70 | 0.5s | trained for 0.5 s | 2 seeds: 0, 1 | 11.50 [10.00, 13.00] (+4.5 %) | " in val
    assert "the mean of 2 seeds against the mean of 1" in val
    write(tmp_path / "val_ptinet70_h05_s1_ptinet.json", 11.5)  # now 10.75 against 11: chosen, test on its 2 seeds
    table = "\n".join(summary.trajectory(tmp_path))
    assert ("| ptinet70 | model trained for 0.5 s | annotated | 2 seeds: 0, 1 | 8.50 [8.00, 9.00] (-57.5 %) | - | - |"
            in table)


def test_an_alternative_whose_val_and_test_seeds_differ_is_refused(tmp_path):
    write(tmp_path / "val_ptinet70_ptinet.json", 11.0)
    write(tmp_path / "val_ptinet70_h05_ptinet.json", 10.0)
    write(tmp_path / "val_ptinet70_h05_s1_ptinet.json", 10.0)
    write(tmp_path / "eval_ptinet70_h05_ptinet.json", 8.0)  # seed 1's test look is missing
    with pytest.raises(ValueError, match=r"ptinet70_h05 has val files for seeds \[0, 1\], test files for \[0\]"):
        summary.chosen(tmp_path, "ptinet70")


def test_seed_files_without_seed_0s_are_refused(tmp_path):
    write(tmp_path / "eval_default_s1_ptinet.json", 12.0)
    with pytest.raises(ValueError, match="eval_default_s1_ptinet.json without seed 0's eval_default_ptinet.json"):
        summary.trajectory(tmp_path)


def test_a_seed_file_on_other_windows_is_refused(tmp_path):
    write(tmp_path / "eval_default_ptinet.json", 10.0)
    write(tmp_path / "eval_default_s1_ptinet.json", 12.0, n=99)
    with pytest.raises(ValueError, match="eval_default_s1_ptinet.json.*expected 100 windows.*got 99"):
        summary.trajectory(tmp_path)


def test_the_set_up_also_trained_on_bystanders_gets_its_own_row_over_its_seeds(tmp_path):
    write(tmp_path / "eval_ptinet70_ptinet.json", 12.0)
    write(tmp_path / "eval_ptinet70_all_ptinet.json", 9.0)
    write(tmp_path / "eval_ptinet70_all_s2_ptinet.json", 11.0)
    table = "\n".join(summary.trajectory(tmp_path))
    assert "| ptinet70 | model | annotated | 1 seed: 0 | 12.00 (-40.0 %) |" in table  # its own seed files only
    assert (f"| ptinet70 | model {summary.ALL} | annotated | 2 seeds: 0, 2 | 10.00 [9.00, 11.00] (-50.0 %) |"
            in table)
