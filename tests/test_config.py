"""TrainConfig: paper defaults, the learning-rate rule, plain-data round trip, resume differences."""
from __future__ import annotations

import pytest

from model.network.config import LossConfig, TrainConfig, resolve


def test_paper_defaults():
    c = TrainConfig(shards="s", out="o")
    assert (c.lr, c.eps, c.weight_decay, c.lr_power, c.epochs, c.batch_size) == (1e-4, 1e-9, 1e-4, 0.9, 200, 4)
    assert c.loss == LossConfig(1.0, 1.0, 1.0, 1.0)


def test_the_protocol_resolves_what_the_config_leaves_to_it_into_a_new_config():
    c = TrainConfig(shards="s", out="o")
    assert (c.obs_len, c.horizon_s, c.train_stride, c.drop_crossing_in_obs, c.class_weights) == (0, 0.0, 0, None, None)
    r = resolve(c)
    assert (r.obs_len, r.horizon_s, r.train_stride, r.drop_crossing_in_obs, r.scheme) == (16, 1.5, 16, True, "default")
    assert r.class_weights is False and resolve(r) == r
    assert (c.obs_len, c.class_weights) == (0, None)  # the config given is left as it was
    pie = resolve(TrainConfig(shards="s", out="o", protocol="pie", obs_len=20))
    assert (pie.obs_len, pie.train_stride, pie.drop_crossing_in_obs, pie.train_all_pedestrians) == (20, 7, False, True)
    assert resolve(TrainConfig(shards="s", out="o", protocol="pcpa")).class_weights is True
    with pytest.raises(ValueError, match="pcpa's samples only"):
        resolve(TrainConfig(shards="s", out="o", train_max_time_to_event=90))


def test_polynomial_decay():
    c = TrainConfig(shards="s", out="o", lr=1e-3, epochs=10)
    assert c.lr_at(0) == pytest.approx(1e-3)
    assert c.lr_at(5) == pytest.approx(1e-3 * 0.5**0.9)
    assert c.lr_at(10) == 0.0


def test_round_trip_through_plain_data():
    c = TrainConfig(shards="s", out="o", frames=False, seed=7).with_model(hidden=8, behaviour_columns=(2, 0))
    d = c.to_dict()
    assert isinstance(d["model"], dict) and isinstance(d["loss"], dict)
    d["model"]["behaviour_columns"] = list(d["model"]["behaviour_columns"])  # as a JSON reader would give it
    assert TrainConfig.from_dict(d) == resolve(c)  # a stored config is a resolved one


def test_differences_ignore_where_and_how_fast():
    a = TrainConfig(shards="s", out="o")
    b = TrainConfig(shards="s", out="o", epochs=300, device="cpu", threads=2, workers=3, resume=True)
    assert a.differences(b) == []
    assert a.differences(a.with_model(hidden=8)) == ["model.hidden: 512 != 8"]


def test_bad_values_and_unknown_fields():
    with pytest.raises(ValueError, match="batch_size must be >= 1, got 0"):
        TrainConfig(shards="s", out="o", batch_size=0)
    with pytest.raises(ValueError, match="lr must be > 0"):
        TrainConfig(shards="s", out="o", lr=0)
    with pytest.raises(ValueError, match=r"unknown fields \['colour'\]"):
        TrainConfig.from_dict({"shards": "s", "out": "o", "colour": 1})
