"""PTINet: shapes for JAAD, PIE and TITAN input sizes, input coding, pixel round trip, loss, switches."""
from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch
from torch import nn
from torch.nn import functional as F

import data_manifest
from model.network.config import LossConfig, ModelConfig
from model.network.ptinet import (CrossingHead, GroupCoder, ObservationEncoder, PTINet, SampleCrossingHead, StepCrossingHead,
                           StepDecoder, TrajectoryDecoder, build_ptinet, ptinet_loss)

SMALL = dict(hidden=16, latent=8, decoder_hidden=16, attributes_hidden=8)


def reference_step_loop(decoder: StepDecoder, feature: torch.Tensor, first: torch.Tensor, horizon: int, step):
    """The oracle of the fused decoders: ``decoder``'s own ``nn.LSTMCell`` and head stepped ``horizon`` times from
    F (B, D) and the first input (B, in_dim), ``step(prev_input, output) -> next_input`` closing the loop;
    (B, horizon, out_dim)."""
    h, c = decoder.initial_state(feature)
    x, outs = first, []
    for _ in range(horizon):
        h, c = decoder.cell(torch.cat([x, feature], dim=-1) if decoder.every_step else x, (h, c))
        y = decoder.head(h)
        outs.append(y)
        x = step(x, y)
    return torch.stack(outs, dim=1)


def fake_batch(cfg: ModelConfig, *, b: int = 3, m: int = 16, n: int = 15, size=(1920, 1080), seed: int = 0) -> dict:
    """Raw codes within each column's vocabulary (with some unknowns), boxes moving right."""
    g = torch.Generator().manual_seed(seed)

    def codes(cols, shape):
        out = torch.zeros(*shape, len(cols))
        for j, w in enumerate(cols):
            out[..., j] = torch.randint(-1, w, shape, generator=g).float() if w else torch.randn(shape, generator=g)
        return out

    t = torch.arange(m + n, dtype=torch.float32)
    boxes = torch.stack([100 + 3 * t, 400 + 0 * t, 150 + 3 * t, 520 + 0 * t], dim=-1).expand(b, -1, -1)
    return {
        "obs_boxes": boxes[:, :m], "future_boxes": boxes[:, m:], "image_size": torch.tensor([size] * b, dtype=torch.float32),
        "obs_crossing": torch.zeros(b, m, dtype=torch.long), "future_crossing": torch.randint(-1, 2, (b, n), generator=g),
        "behaviour": codes(cfg.behaviour_columns, (b, m)), "scene": codes(cfg.scene_columns, (b, m)),
        "ego": codes(cfg.ego_columns, (b, m)), "appearance": codes(cfg.appearance_columns, (b, m)),
        "attributes": codes(cfg.attributes_columns, (b,)),
    }


@pytest.mark.parametrize("dataset", ["jaad", "pie", "titan"])
def test_output_shapes_per_dataset(dataset):
    manifest = data_manifest.load(dataset)
    cfg = ModelConfig.for_manifest(manifest, **SMALL)
    net = build_ptinet(cfg)
    n = {"jaad": 45, "pie": 45, "titan": 15}[dataset]
    out = net(fake_batch(cfg, n=n), horizon=n)
    assert out["boxes"].shape == out["boxes_norm"].shape == (3, n, 4)
    assert out["cross_logit"].shape == (3, n) and out["kl"].shape == out["recon"].shape == (3,)
    # Input widths follow the manifest; a group with no columns has no encoder.
    for g in ("behaviour", "scene", "ego"):
        assert (g in net.encoders.context) == (manifest.width(g) > 0)
        if g in net.encoders.context:
            assert net.encoders.context[g].input_dim == manifest.width(g)
    assert net.encoders.attributes.input_dim == manifest.width("attributes")


def test_titan_has_no_scene_or_ego_encoder():
    net = build_ptinet(ModelConfig.for_manifest(data_manifest.load("titan"), **SMALL))
    assert sorted(net.encoders.context) == ["behaviour"]


def test_widths_from_manifest_columns():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"))
    assert cfg.width("behaviour") == 2 + 2 + 2 + 5 + 4 and cfg.width("ego") == 5
    assert cfg.attributes_columns[2] == 0  # group_size is numeric: one standardised input


def test_group_coder_one_hot_unknown_and_numeric():
    coder = GroupCoder(columns=(3, 0))
    coder.fit(np.array([[0, 10.0], [1, 20.0], [2, np.nan]], np.float32))
    assert coder.mean[1].item() == pytest.approx(15.0) and coder.std[1].item() == pytest.approx(5.0)
    x = coder(torch.tensor([[2.0, 20.0], [-1.0, float("nan")]]))
    torch.testing.assert_close(x, torch.tensor([[0.0, 0.0, 1.0, 1.0], [0.0, 0.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="expected 2 columns"):
        coder(torch.zeros(1, 3))


def test_zero_velocity_decoder_predicts_the_last_box_in_pixels():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    net = build_ptinet(cfg).eval()
    nn_head = net.trajectory_decoder.head
    torch.nn.init.zeros_(nn_head.weight)
    torch.nn.init.zeros_(nn_head.bias)
    batch = fake_batch(cfg, size=(1280, 720))
    out = net(batch, horizon=15)
    assert out["boxes"].dtype == torch.float64  # pixels are assembled in float64 (see PTINet.forward)
    torch.testing.assert_close(out["boxes"], batch["obs_boxes"][:, -1:].expand(-1, 15, -1).double())


def test_constant_velocity_head_extrapolates_in_pixels():
    """A head that outputs the (normalised) observed velocity continues the straight line exactly."""
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    net = build_ptinet(cfg).eval()
    net.vel_std.fill_(0.5)
    head = net.trajectory_decoder.head
    torch.nn.init.zeros_(head.weight)
    step = torch.tensor([3 / 1920, 0.0, 3 / 1920, 0.0]) / 0.5  # 3 px per frame, normalised and standardised
    with torch.no_grad():
        head.bias.copy_(step)
    batch = fake_batch(cfg)
    out = net(batch, horizon=15)
    torch.testing.assert_close(out["boxes"], batch["future_boxes"].double(), rtol=0, atol=1e-3)


def test_residual_cv_starts_as_the_constant_velocity_baseline():
    """trajectory_output="residual_cv": a fresh model (zero head) is the constant-velocity baseline in pixels;
    a non-zero head moves it away; "velocity" (the paper) is not."""
    from model.evaluation.baselines import constant_velocity

    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, trajectory_output="residual_cv")
    torch.manual_seed(0)
    net = build_ptinet(cfg).eval()
    net.vel_std.fill_(0.01)
    batch = fake_batch(cfg)
    t = torch.arange(16, dtype=torch.float32)[None, :, None]
    batch["obs_boxes"] = batch["obs_boxes"] + torch.tensor([[[0.0, 1.0, 0.0, 1.0]]]) * t * torch.arange(3.0)[:, None, None]
    with torch.no_grad():
        out = net(batch, horizon=15)
    cv = constant_velocity(batch["obs_boxes"].numpy().astype(np.float64), 15)
    np.testing.assert_allclose(out["boxes"].numpy(), cv, rtol=0, atol=1e-2)
    with torch.no_grad():
        net.trajectory_decoder.head.bias.fill_(1.0)
        assert (net(batch, horizon=15)["boxes"] - torch.as_tensor(cv, dtype=torch.float32)).abs().max() > 1.0
    plain = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)).eval()
    assert plain.trajectory_decoder.head.weight.abs().sum() > 0


def test_unknown_trajectory_output_is_refused():
    with pytest.raises(ValueError, match="trajectory_output: expected one of .* got 'positions'"):
        ModelConfig(trajectory_output="positions")


def test_fit_normalisation_sets_velocity_std_and_numeric_stats():
    class W:  # the fields of model.windows.cut.Windows that fit_normalisation reads
        image_size = np.array([[100, 50]] * 2)
        obs_boxes = np.cumsum(np.ones((2, 4, 4), np.float32), axis=1)
        future_boxes = obs_boxes[:, -1:] + np.cumsum(np.ones((2, 3, 4), np.float32), axis=1)
        groups = {"behaviour": np.zeros((2, 4, 5)), "scene": np.zeros((2, 4, 5)), "ego": np.zeros((2, 4, 1))}
        attributes = np.tile(np.arange(12, dtype=np.float32), (2, 1))

        def __len__(self):
            return 2

    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    net = build_ptinet(cfg)
    net.fit_normalisation(W())
    assert net.vel_std.tolist() == [1.0] * 4  # constant steps have zero spread: falls back to 1
    assert net.encoders.coders["attributes"].mean[2].item() == pytest.approx(2.0)  # group_size column


def test_appearance_is_read_only_when_asked():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    assert "appearance" not in build_ptinet(cfg).encoders.context  # the paper's inputs by default
    torch.manual_seed(0)
    net = build_ptinet(replace(cfg, use_appearance=True)).eval()
    assert net.encoders.context["appearance"].encoder.input_size == 48  # 24 binary flags, one-hot
    batch = fake_batch(cfg)
    before = net(batch, horizon=15, sample=False)["cross_logit"]
    batch["appearance"] = 1 - batch["appearance"].clamp(min=0)  # every flag flipped
    assert not torch.allclose(before, net(batch, horizon=15, sample=False)["cross_logit"])


def test_loss_masks_unknown_intention_and_weights_terms():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    net = build_ptinet(cfg)
    batch = fake_batch(cfg)
    out = net(batch, horizon=15)
    batch["future_crossing"] = torch.full((3, 15), -1)
    terms = ptinet_loss(out, batch, LossConfig())
    assert terms["bce"].item() == 0.0
    batch["future_crossing"][0, 0] = 1
    one = ptinet_loss(out, batch, LossConfig())
    expect = torch.nn.functional.softplus(-out["cross_logit"][0, 0])  # BCE of one positive target
    assert one["bce"].item() == pytest.approx(expect.item(), rel=1e-5)
    w = LossConfig(lambda_traj=2.0, lambda_int=3.0, beta=0.5, lambda_recon=0.25)
    t = ptinet_loss(out, batch, w)
    manual = 2.0 * (0.5 * t["kl"] + t["traj"] + 0.25 * t["recon"]) + 3.0 * t["bce"]
    assert t["loss"].item() == pytest.approx(manual.item(), rel=1e-6)


def test_rmse_is_over_image_normalised_boxes():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    batch = fake_batch(cfg, b=1, n=2)
    out = {"boxes_norm": batch["future_boxes"] / torch.tensor([1920.0, 1080, 1920, 1080]) + 0.1,
           "cross_logit": torch.zeros(1, 2), "kl": torch.zeros(1), "recon": torch.zeros(1)}
    out["boxes"] = out["boxes_norm"]
    assert ptinet_loss(out, batch, LossConfig())["traj"].item() == pytest.approx(0.1, rel=1e-4)


def test_displacement_loss_is_centre_plus_size_error_in_image_heights():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    batch = fake_batch(cfg, b=2, n=3)
    scale = torch.tensor([1920.0, 1080, 1920, 1080])
    # centre moved by (30, 40) px = 50 px, size unchanged; then size grown by (0, 108) px around the same centre
    shift = torch.tensor([30.0, 40, 30, 40])
    grow = torch.tensor([0.0, -54, 0, 54])
    out = {"boxes_norm": (batch["future_boxes"] + shift) / scale, "cross_logit": torch.zeros(2, 3),
           "kl": torch.zeros(2), "recon": torch.zeros(2)}
    traj = ptinet_loss(out, batch, LossConfig(trajectory="displacement"))["traj"].item()
    assert traj == pytest.approx(50 / 1080, rel=1e-4)
    out["boxes_norm"] = (batch["future_boxes"] + grow) / scale
    traj = ptinet_loss(out, batch, LossConfig(trajectory="displacement"))["traj"].item()
    assert traj == pytest.approx(108 / 1080, rel=1e-4)


def test_loss_horizons_average_the_loss_over_each_prefix():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    batch = fake_batch(cfg, b=2, n=4)
    scale = torch.tensor([1920.0, 1080, 1920, 1080])
    shift = torch.zeros(2, 4, 4)
    shift[:, 3] = torch.tensor([0.0, 108, 0, 108])  # only the last step is off, by 108 px = 0.1 image heights
    out = {"boxes_norm": (batch["future_boxes"] + shift) / scale, "cross_logit": torch.zeros(2, 4),
           "kl": torch.zeros(2), "recon": torch.zeros(2)}
    whole = ptinet_loss(out, batch, LossConfig(trajectory="displacement"))["traj"].item()
    assert whole == pytest.approx(0.1 / 4, rel=1e-4)
    # prefixes 1 and 2 steps see no error; the mean over the 3 prefixes (1, 2, 4 steps) is a third of it
    short = ptinet_loss(out, batch, LossConfig(trajectory="displacement"), prefixes=(2, 1))["traj"].item()
    assert short == pytest.approx(whole / 3, abs=1e-5)  # (the loss adds 1e-6 per term for a finite gradient at 0)
    with pytest.raises(ValueError, match="prefixes"):
        ptinet_loss(out, batch, LossConfig(), prefixes=(4,))
    assert LossConfig(horizons_s=[0.5, 1]).horizons_s == (0.5, 1.0)  # lists from a checkpoint's JSON
    with pytest.raises(ValueError, match="horizons_s"):
        LossConfig(horizons_s=(0.0,))


def test_pos_weight_and_onset_only_change_the_bce_as_documented():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    batch = fake_batch(cfg, b=2, n=2)
    batch["future_crossing"] = torch.tensor([[1, 0], [1, 1]])
    batch["obs_crossing"] = torch.zeros_like(batch["obs_crossing"])
    batch["obs_crossing"][1, -1] = 1  # window 1 is already crossing
    logits = torch.tensor([[0.3, -0.2], [1.0, 2.0]])
    out = {"boxes_norm": batch["future_boxes"] / 1000, "cross_logit": logits, "kl": torch.zeros(2), "recon": torch.zeros(2)}
    pos, neg = F.softplus(-logits), F.softplus(logits)
    weighted = ptinet_loss(out, batch, LossConfig(pos_weight=4.0))["bce"].item()
    assert weighted == pytest.approx(((4 * pos[0, 0] + neg[0, 1] + 4 * pos[1, 0] + 4 * pos[1, 1]) / 4).item(), rel=1e-5)
    onset = ptinet_loss(out, batch, LossConfig(onset_only=True))["bce"].item()
    assert onset == pytest.approx(((pos[0, 0] + neg[0, 1]) / 2).item(), rel=1e-5)
    with pytest.raises(ValueError, match="trajectory"):
        LossConfig(trajectory="huber")



def test_the_window_crossing_target_is_one_bce_a_window_of_its_highest_step_logit():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    batch = fake_batch(cfg, b=4, n=3)
    # crossing at one step; known and never crossing; unknown steps and no crossing (left out); already
    # crossing during observation (left out with onset_only)
    batch["future_crossing"] = torch.tensor([[0, 1, 0], [0, 0, 0], [0, -1, 0], [1, 1, 1]])
    batch["obs_crossing"] = torch.zeros_like(batch["obs_crossing"])
    batch["obs_crossing"][3, -1] = 1
    logits = torch.tensor([[0.3, -0.2, 0.1], [1.0, 2.0, -1.0], [5.0, 5.0, 5.0], [-3.0, -3.0, -3.0]])
    out = {"boxes_norm": batch["future_boxes"] / 1000, "cross_logit": logits, "kl": torch.zeros(4), "recon": torch.zeros(4)}
    loss = LossConfig(crossing_target="window", pos_weight=4.0, onset_only=True)
    bce = ptinet_loss(out, batch, loss)["bce"].item()
    assert bce == pytest.approx(((4 * F.softplus(torch.tensor(-0.3)) + F.softplus(torch.tensor(2.0))) / 2).item(), rel=1e-5)
    assert bce != pytest.approx(ptinet_loss(out, batch, replace(loss, crossing_target="steps"))["bce"].item())
    with pytest.raises(ValueError, match="crossing_target"):
        LossConfig(crossing_target="sample")

@pytest.mark.parametrize("switch", ["use_vae", "use_behaviour", "use_scene", "use_attributes", "use_ego"])
def test_ablation_switches_remove_their_part(switch):
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, **{switch: False})
    net = build_ptinet(cfg)
    out = net(fake_batch(cfg), horizon=5)
    assert out["boxes"].shape == (3, 5, 4)
    if switch == "use_vae":
        assert out["kl"].abs().sum() == 0 and not any("to_gaussian" in k for k in net.state_dict())
    elif switch == "use_attributes":
        assert net.encoders.attributes is None
    else:
        assert switch[4:] not in net.encoders.context
    full = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL))
    assert (net.feature_dim < full.feature_dim) == (switch != "use_vae")


def test_frames_and_flow_inputs():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, use_frames=True, use_flow=True,
                                   conv_filters=2, frame_feature=8, frame_downsample=4, flow_backbone="resnet18",
                                   flow_feature=8, flow_downsample=8)
    net = build_ptinet(cfg).eval()
    batch = fake_batch(cfg, b=1, m=2)
    batch["frames"] = torch.randint(0, 256, (1, 2, 240, 420, 3), dtype=torch.uint8)
    batch["flow"] = torch.randn(1, 2, 2, 240, 420)
    assert net(batch, horizon=3)["boxes"].shape == (1, 3, 4)
    assert net.feature_dim == 8 * 4 + 8 + 8 + 8


def test_every_step_decoder_reads_the_feature_at_every_step():
    """decoder_feature="every_step": the decoder's input is [its last output, F] at each step, so
    changing F changes a step's output even with the initial state held fixed."""
    torch.manual_seed(0)
    dec = StepDecoder(feature_dim=4, in_dim=1, out_dim=1, hidden=8, every_step=True)
    assert dec.cell.input_size == 5
    for layer in (dec.init_h, dec.init_c):  # the state no longer depends on F
        nn.init.zeros_(layer.weight)
    f = torch.randn(2, 4)
    a, b = (reference_step_loop(dec, feature, torch.zeros(2, 1), 3, lambda x, y: y) for feature in (f, f + 1))
    assert (a - b).abs().min() > 0
    net = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, decoder_feature="every_step"))
    assert net.trajectory_decoder.cell.input_size == 8 + net.feature_dim
    assert net.crossing_head.decoder.cell.input_size == 1 + net.feature_dim
    assert net(fake_batch(net.config), horizon=5)["boxes"].shape == (3, 5, 4)
    with pytest.raises(ValueError, match="decoder_feature: expected one of .* got 'never'"):
        ModelConfig(decoder_feature="never")


def test_bad_config_and_horizon():
    with pytest.raises(ValueError, match="hidden must be >= 1, got 0"):
        ModelConfig(hidden=0)
    net = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL))
    with pytest.raises(ValueError, match="horizon must be >= 1, got 0"):
        net(fake_batch(net.config), horizon=0)


def test_paper_default_sizes():
    cfg = ModelConfig()
    assert (cfg.hidden, cfg.latent, cfg.layers, cfg.attributes_hidden) == (512, 64, 2, 64)
    assert (cfg.conv_filters, cfg.conv_kernel, cfg.flow_backbone) == (32, 5, "resnet50")
    assert math.isclose(cfg.flow_scale, 10.0)


def test_bf16_encoders_and_channels_last_keep_outputs_close():
    """bf16 only inside the frame/flow encoders: boxes stay float64 pixels and near the fp32 result."""
    base = dict(**SMALL, use_frames=True, use_flow=True, conv_filters=2, frame_feature=8, frame_downsample=4,
                flow_backbone="resnet18", flow_feature=8, flow_downsample=8)
    batch = fake_batch(ModelConfig.for_manifest(data_manifest.load("jaad"), **base), b=1, m=2)
    batch["frames"] = torch.randint(0, 256, (1, 2, 240, 420, 3), dtype=torch.uint8)
    batch["flow"] = torch.randn(1, 2, 2, 240, 420)
    outs = {}
    for name, kw in {"fp32": {}, "bf16": {"media_bf16": True}, "cl": {"channels_last": True}}.items():
        torch.manual_seed(0)
        net = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **base, **kw)).eval()
        with torch.no_grad():
            outs[name] = net(batch, horizon=5)["boxes"]
    assert outs["bf16"].dtype == torch.float64
    torch.testing.assert_close(outs["cl"], outs["fp32"], rtol=1e-4, atol=1e-2)
    assert (outs["bf16"] - outs["fp32"]).abs().max() < 2.0  # pixels; the bench states the same tolerance
    assert build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **base, channels_last=True)) \
        .encoders.flow.backbone.conv1.weight.is_contiguous(memory_format=torch.channels_last)


@pytest.mark.parametrize("kind", ["rmse", "displacement"])
def test_trajectory_loss_leaves_out_steps_past_the_tracks_end(kind):
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    batch = fake_batch(cfg, b=2, n=4)
    pred = (batch["future_boxes"] / torch.tensor([1920.0, 1080, 1920, 1080]) + 0.01).requires_grad_()
    out = {"boxes_norm": pred, "cross_logit": torch.zeros(2, 4), "kl": torch.zeros(2), "recon": torch.zeros(2)}
    full = ptinet_loss(out, batch, LossConfig(trajectory=kind))["traj"]
    batch["future_boxes"] = batch["future_boxes"].clone()
    batch["future_boxes"][1, 2:] = float("nan")  # window 1 ends two steps early
    cut = ptinet_loss(out, batch, LossConfig(trajectory=kind))["traj"]
    assert cut.item() == pytest.approx(full.item(), rel=1e-5)  # the same error on every known step
    cut.backward()
    assert torch.isfinite(pred.grad).all() and pred.grad[1, 2:].abs().sum() == 0


def test_dropout_acts_in_training_only():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, dropout=0.5)
    net = build_ptinet(cfg)
    batch = fake_batch(cfg)
    net.eval()
    a, b = (net(batch, horizon=5)["cross_logit"] for _ in range(2))
    assert torch.equal(a, b)
    net.train()
    torch.manual_seed(0)
    feature = net.encode(batch, sample=False)[0]
    assert (feature == 0).float().mean() > 0.3  # about half the features dropped
    with pytest.raises(ValueError, match="dropout"):
        ModelConfig(dropout=1.0)


@pytest.mark.parametrize("box_input, invariant", [("image", False), ("last", True)])
def test_box_input_last_hides_the_position_from_the_encoder(box_input, invariant):
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, box_input=box_input)
    net = build_ptinet(cfg).eval()
    batch = fake_batch(cfg)
    moved = {**batch, "obs_boxes": batch["obs_boxes"] + torch.tensor([300.0, 100, 300, 100])}
    a, b = net.encode(batch, sample=False)[0], net.encode(moved, sample=False)[0]
    assert torch.allclose(a, b, atol=1e-6) == invariant
    with pytest.raises(ValueError, match="box_input"):
        ModelConfig(box_input="centre")


# Labels, and what is derived from them, that no input set may read (issue: input sets).
LABELS = ("crossing", "cross", "crossing_point", "decision_point", "critical_point", "exp_start_point", "intention",
          "intention_prob")


@pytest.mark.parametrize("dataset", ["jaad", "pie", "titan"])
def test_no_group_of_any_dataset_holds_a_label(dataset):
    manifest = data_manifest.load(dataset)
    for group in ("behaviour", "scene", "ego", "attributes", "appearance"):
        assert not set(manifest.column_names(group)) & set(LABELS), (dataset, group)


@pytest.mark.parametrize("dataset", ["jaad", "pie", "titan"])
@pytest.mark.parametrize("inputs", ["observable", "annotated"])
@pytest.mark.parametrize("joint", [False, True], ids=["", "crossing_reads_trajectory"])
@pytest.mark.parametrize("head", ["steps", "sample"])
def test_outputs_do_not_depend_on_labels_or_on_groups_outside_the_input_set(dataset, inputs, joint, head):
    from model.network.config import ANNOTATED_GROUPS

    cfg = ModelConfig.for_manifest(data_manifest.load(dataset), **SMALL, use_appearance=True,
                                   crossing_reads_trajectory=joint, crossing_head=head)
    if inputs == "observable":
        cfg = replace(cfg, **{f"use_{g}": False for g in ANNOTATED_GROUPS})
    assert cfg.input_set == inputs
    torch.manual_seed(0)
    net = build_ptinet(cfg).eval()
    batch = fake_batch(cfg)
    before = net(batch, horizon=15, sample=False)
    changed = dict(batch, obs_crossing=torch.ones_like(batch["obs_crossing"]),
                   future_crossing=1 - batch["future_crossing"].clamp(min=0), future_boxes=batch["future_boxes"] * 0)
    if inputs == "observable":  # every annotated group scrambled: JAAD's motion_direction attribute among them
        changed.update({g: torch.randn_like(batch[g]) for g in ANNOTATED_GROUPS})
    after = net(changed, horizon=15, sample=False)
    assert torch.equal(before["boxes"], after["boxes"]) and torch.equal(before["cross_logit"], after["cross_logit"])


def test_lean_visual_inputs_reach_the_decoders():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, use_crop=True, use_flow_stats=True,
                                   crop_feature=8, flow_stats_feature=8)
    torch.manual_seed(0)
    net = build_ptinet(cfg).eval()
    assert net.feature_dim == 8 * 4 + 8 + 8 + 8 and net.encoders.frames is None and net.encoders.flow is None
    batch = fake_batch(cfg, b=2, m=4)
    g = torch.Generator().manual_seed(3)
    batch["crop"] = torch.randint(0, 256, (2, 4, 32, 32, 3), generator=g, dtype=torch.uint8)
    batch["flow_stats"] = torch.randn(2, 4, 12, generator=g)
    out = net(batch, horizon=3)
    assert out["boxes"].shape == (2, 3, 4)
    crop, stats = net.media_features(batch)
    assert crop.shape == stats.shape == (2, 8)
    assert not torch.allclose(net.media_features(dict(batch, crop=255 - batch["crop"]))[0], crop)
    assert not torch.allclose(net.media_features(dict(batch, flow_stats=batch["flow_stats"] + 5))[1], stats)


def _reference_decode(net: PTINet, batch: dict, horizon: int) -> dict:
    """The decoders as a plain loop: :func:`reference_step_loop` of each decoder (nn.LSTMCell, then the head)
    with its step function, the velocity added to the box after the head; the intention decoder reads its
    last probability and, with ``crossing_reads_trajectory``, the trajectory decoder's new ``[box, vel]``."""
    feature, last, _, _ = net.encode(batch, sample=False)
    base = net.base_velocity(batch)
    xs = []

    def next_box(x, out):
        vel = out + base
        xs.append(torch.cat([x[:, :4] + vel * net.vel_std, vel], dim=-1))
        return xs[-1]

    vel = reference_step_loop(net.trajectory_decoder, feature, last, horizon, next_box) + base[:, None]
    boxes_norm = last[:, None, :4] + torch.cumsum(vel * net.vel_std, dim=1)
    joint = net.config.crossing_reads_trajectory
    start = feature.new_zeros(feature.shape[0], 1)
    step = iter(range(1, horizon + 1))

    def next_p(p, out):
        k = next(step)
        return torch.cat([torch.sigmoid(out), xs[k]], dim=1) if joint and k < horizon else torch.sigmoid(out)

    first = torch.cat([start, xs[0]], dim=1) if joint else start
    logits = reference_step_loop(net.crossing_head.decoder, feature, first, horizon, next_p).squeeze(-1)
    return {"boxes": boxes_norm * net._scale(batch), "cross_logit": logits}


@pytest.mark.parametrize("switches", [dict(), dict(trajectory_output="residual_cv"), dict(decoder_feature="every_step"),
                                      dict(trajectory_output="residual_cv", decoder_feature="every_step", use_vae=False),
                                      dict(crossing_reads_trajectory=True, decoder_feature="every_step")])
def test_fused_decoders_equal_the_reference_step_loop(switches):
    """PTINet.decode (fused gates, one sigmoid for three gates) gives the reference loop's boxes and
    logits within float32 rounding, with random (non-zero) heads so that the fed-back output matters."""
    torch.manual_seed(0)
    net = build_ptinet(ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, **switches)).eval()
    with torch.no_grad():
        for head in (net.trajectory_decoder.head, net.crossing_head.decoder.head):
            head.weight.normal_(0, 0.3)
            head.bias.normal_(0, 0.3)
        net.vel_std.copy_(torch.tensor([0.002, 0.001, 0.002, 0.001]))
        batch = fake_batch(net.config, b=5)
        out, ref = net(batch, horizon=45, sample=False), _reference_decode(net, batch, 45)
    assert (out["boxes"] - ref["boxes"]).abs().max() < 1e-3  # pixels, boxes of ~1000 px after 45 steps
    assert (out["boxes"] - batch["obs_boxes"][:, -1:]).abs().max() > 1  # the decoder moved the boxes
    torch.testing.assert_close(out["cross_logit"], ref["cross_logit"], atol=1e-5, rtol=1e-5)
    assert ref["cross_logit"].std() > 1e-3  # and the intention decoder's steps differ


def test_the_crossing_decoder_can_read_the_decoded_trajectory():
    """With crossing_reads_trajectory the crossing logits move with the predicted trajectory (here: the same
    features, another trajectory head), and without it they do not."""
    for joint in (False, True):
        cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, crossing_reads_trajectory=joint)
        torch.manual_seed(0)
        net = build_ptinet(cfg).eval()
        assert net.crossing_head.decoder.cell.input_size == 1 + 8 * joint
        batch = fake_batch(cfg)
        before = net(batch, horizon=6, sample=False)["cross_logit"]
        with torch.no_grad():
            net.trajectory_decoder.head.bias.add_(0.5)
        after = net(batch, horizon=6, sample=False)["cross_logit"]
        assert torch.equal(before, after) != joint


def test_the_trajectory_decoder_can_read_the_crossing_probability():
    """With trajectory_reads_crossing the predicted boxes move with the intention decoder (another crossing
    head bias, the same features) and equal a plain loop that feeds each step's probability p to the
    trajectory cell and adds p times the crossing velocity (in the last box's heights); the crossing logits
    are the intention decoder's alone. Without it they do not move."""
    for reads in (False, True):
        cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, trajectory_output="residual_cv",
                                       trajectory_reads_crossing=reads)
        torch.manual_seed(0)
        net = build_ptinet(cfg).eval()
        assert net.trajectory_decoder.cell.input_size == 8 + reads
        with torch.no_grad():
            net.trajectory_decoder.head.weight.normal_(0, 0.3)  # residual_cv starts at zero: make it read h
            if reads:
                assert not net.trajectory_decoder.crossing_velocity[-1].weight.any()  # starts as without it
                net.trajectory_decoder.crossing_velocity[-1].weight.normal_(0, 1.0)
            net.vel_std.copy_(torch.tensor([0.002, 0.001, 0.002, 0.001]))
            batch = fake_batch(cfg, b=4)
            before = net(batch, horizon=6, sample=False)
            net.crossing_head.decoder.head.bias.add_(2.0)
            after = net(batch, horizon=6, sample=False)
        assert torch.equal(before["boxes"], after["boxes"]) != reads
        assert not torch.equal(before["cross_logit"], after["cross_logit"])
    feature, last, _, _ = net.encode(batch, sample=False)
    base = net.base_velocity(batch)
    with torch.no_grad():
        height = (last[:, 3:4] - last[:, 1:2])  # the crossing velocity is in box heights a frame
        crossing_vel = net.trajectory_decoder.crossing_velocity(torch.cat([feature, last], dim=1)) * height / net.vel_std
        logits = reference_step_loop(net.crossing_head.decoder, feature, feature.new_zeros(4, 1), 6,
                                     lambda x, out: torch.sigmoid(out)).squeeze(-1)
        p = torch.sigmoid(logits)
        step = iter(range(1, 7))

        def next_x(x, out):
            k = next(step)
            vel = out + base + p[:, k - 1:k] * crossing_vel
            return torch.cat([x[:, :4] + vel * net.vel_std, vel, p[:, k:k + 1] if k < 6 else p[:, :1]], dim=1)

        vel = reference_step_loop(net.trajectory_decoder, feature, torch.cat([last, p[:, :1]], dim=1), 6,
                                  next_x) + base[:, None] + p[..., None] * crossing_vel[:, None]
    ref = (last[:, None, :4] + torch.cumsum(vel * net.vel_std, dim=1)) * net._scale(batch)
    assert (after["boxes"] - ref).abs().max() < 1e-3
    torch.testing.assert_close(after["cross_logit"], logits, atol=1e-5, rtol=1e-5)
    with pytest.raises(ValueError, match="trajectory_reads_crossing needs crossing_head 'steps'"):
        ModelConfig(crossing_head="sample", trajectory_reads_crossing=True)


def test_a_sample_head_gives_one_crossing_logit_a_window():
    """crossing_head "sample": no intention decoder; the window's one logit at every step, read from F and,
    with crossing_reads_trajectory, the trajectory decoder's last state (which a trajectory head moves)."""
    for joint in (False, True):
        cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, crossing_head="sample",
                                       crossing_reads_trajectory=joint)
        torch.manual_seed(0)
        net = build_ptinet(cfg).eval()
        assert isinstance(net.crossing_head, SampleCrossingHead)
        assert net.crossing_head.net[0].in_features == net.feature_dim + 16 * joint  # decoder_hidden
        batch = fake_batch(cfg, b=5)
        before = net(batch, horizon=6, sample=False)["cross_logit"]
        assert before.shape == (5, 6) and torch.equal(before, before[:, :1].expand(-1, 6))
        assert before[:, 0].std() > 0  # windows differ
        with torch.no_grad():
            net.trajectory_decoder.cell.bias_hh.add_(0.5)  # another decoded trajectory, the same F
        after = net(batch, horizon=6, sample=False)["cross_logit"]
        assert torch.equal(before, after) != joint
    with pytest.raises(ValueError, match="crossing_head: expected one of"):
        ModelConfig(crossing_head="window")


def test_the_builder_composes_the_parts_the_config_names_in_a_fixed_order():
    """build_ptinet: an ObservationEncoder, a TrajectoryDecoder and the crossing head the config names, sized to
    each other; the same seed gives the same weights, and the parts built by hand in the builder's order give
    the same network."""
    jaad = data_manifest.load("jaad")
    for head, kind in (("steps", StepCrossingHead), ("sample", SampleCrossingHead)):
        cfg = ModelConfig.for_manifest(jaad, **SMALL, crossing_head=head)
        net = build_ptinet(cfg)
        assert isinstance(net.encoders, ObservationEncoder) and isinstance(net.trajectory_decoder, TrajectoryDecoder)
        assert isinstance(net.crossing_head, kind) and isinstance(net.crossing_head, CrossingHead)
        assert net.config is cfg and net.feature_dim == net.trajectory_decoder.feature_dim == net.crossing_head.feature_dim
        assert sorted({k.split(".")[0] for k in net.state_dict()}) == ["crossing_head", "encoders", "trajectory_decoder",
                                                                       "vel_std"]
    from model.network.ptinet import build_crossing_head, build_encoders

    cfg = ModelConfig.for_manifest(jaad, **SMALL)
    torch.manual_seed(0)
    built = build_ptinet(cfg)
    torch.manual_seed(0)
    encoders = build_encoders(cfg)
    by_hand = PTINet(encoders=encoders, config=cfg,
                     trajectory_decoder=TrajectoryDecoder(feature_dim=encoders.feature_dim, hidden=cfg.decoder_hidden),
                     crossing_head=build_crossing_head(cfg, feature_dim=encoders.feature_dim))
    a, b = built.state_dict(), by_hand.state_dict()
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_parts_that_do_not_fit_are_refused_with_what_was_expected():
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    net = build_ptinet(cfg)
    with pytest.raises(ValueError, match=r"PTINet: the trajectory_decoder expected F of 7 features, the encoders give 40"):
        PTINet(encoders=net.encoders, trajectory_decoder=TrajectoryDecoder(feature_dim=7, hidden=4),
               crossing_head=net.crossing_head, config=cfg)
    with pytest.raises(ValueError, match=r"PTINet: the crossing_head expected F of 3 features"):
        PTINet(encoders=net.encoders, trajectory_decoder=net.trajectory_decoder, config=cfg,
               crossing_head=SampleCrossingHead(feature_dim=3, hidden=4, reads_trajectory=False))
    with pytest.raises(ValueError, match=r"StepCrossingHead: expected a decoder of 9 inputs and 1 output, got 1 and 1"):
        StepCrossingHead(decoder=StepDecoder(feature_dim=4, in_dim=1, out_dim=1, hidden=4), reads_trajectory=True)
    with pytest.raises(ValueError, match=r"the behaviour encoder expected 3 inputs, its coder gives 15"):
        ObservationEncoder(trajectory=net.encoders.trajectory, coders=net.encoders.coders,
                           context=nn.ModuleDict({"behaviour": type(net.encoders.trajectory)(input_dim=3, hidden=4, latent=2)}))
    with pytest.raises(ValueError, match=r"expected a trajectory of shape \(B, m, 8\), got \(2, 16, 4\)"):
        net.encoders(fake_batch(cfg, b=2), trajectory=torch.zeros(2, 16, 4), sample=False)
    with pytest.raises(ValueError, match=r"TrajectoryDecoder: expected F of shape \(B, 40\), got \(2, 5\)"):
        net.trajectory_decoder.start(torch.zeros(2, 5), last=torch.zeros(2, 8), base=torch.zeros(2, 4))
    with pytest.raises(ValueError, match="output expected 'velocity' or 'residual_cv', got 'position'"):
        TrajectoryDecoder(feature_dim=4, output="position")


def test_a_crossing_head_is_anything_with_the_interface():
    """decode steps whatever CrossingHead it is given, with the trajectory decoder's new [box, vel] at every step
    and its last hidden state at the end: a head that records what it is handed sees exactly that."""

    class Recording(CrossingHead):
        def start(self, feature):
            return []

        def step(self, state, x):
            return [*state, x]

        def logits(self, state, *, feature, trajectory_hidden, horizon):
            self.seen, self.hidden = state, trajectory_hidden
            return torch.stack([x[:, 0] for x in state], dim=1)  # each step's predicted x1

    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    torch.manual_seed(0)
    net = build_ptinet(cfg).eval()
    head = Recording(feature_dim=net.feature_dim, reads_trajectory=True)
    mine = PTINet(encoders=net.encoders, trajectory_decoder=net.trajectory_decoder, crossing_head=head, config=cfg).eval()
    batch = fake_batch(cfg)
    with torch.no_grad():
        out, ref = mine(batch, horizon=6), net(batch, horizon=6)
    assert len(head.seen) == 6 and head.hidden.shape == (3, 16)  # decoder_hidden
    # the boxes it is handed are the predicted ones (summed step by step there, by cumsum in forward)
    torch.testing.assert_close(out["cross_logit"], out["boxes_norm"][..., 0])
    assert (out["boxes_norm"][:, -1, 0] - out["boxes_norm"][:, 0, 0]).abs().min() > 1e-4  # and they move
    assert torch.equal(out["boxes"], ref["boxes"])  # the head does not touch the trajectory
    for real in (net.crossing_head, build_ptinet(replace(cfg, crossing_head="sample")).crossing_head):
        state = real.start(torch.zeros(3, net.feature_dim))
        for _ in range(4):
            state = real.step(state, torch.zeros(3, 8))
        logits = real.logits(state, feature=torch.zeros(3, net.feature_dim), trajectory_hidden=torch.zeros(3, 16), horizon=4)
        assert logits.shape == (3, 4)


def _legacy_keys(state: dict) -> dict:
    """``state`` with the keys checkpoints had before the network was composed of parts."""
    from model.network.ptinet import LEGACY_PREFIXES

    back = {new: old for old, new in LEGACY_PREFIXES.items()}
    out = {}
    for key, value in state.items():
        prefix = max((p for p in back if key.startswith(p + ".")), key=len, default=None)
        out[f"{back[prefix]}{key[len(prefix):]}" if prefix else key] = value
    return out


@pytest.mark.parametrize("head", ["steps", "sample"])
def test_a_state_dict_of_the_old_layout_loads(head):
    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL, crossing_head=head)
    torch.manual_seed(0)
    net = build_ptinet(cfg).eval()
    old = _legacy_keys(net.state_dict())
    assert {"trajectory.encoder.weight_ih_l0", "context.ego.to_gaussian.bias", "coders.attributes.mean"} <= set(old)
    assert ("intention_decoder.cell.weight_ih" if head == "steps" else "sample_head.net.0.weight") in old
    fresh = build_ptinet(cfg).eval()
    fresh.load_state_dict(old)  # strict
    batch = fake_batch(cfg)
    a, b = net(batch, horizon=5), fresh(batch, horizon=5)
    assert torch.equal(a["boxes"], b["boxes"]) and torch.equal(a["cross_logit"], b["cross_logit"])


def test_a_checkpoint_that_used_the_removed_wide_head_is_refused_by_name(tmp_path):
    """A checkpoint whose config has crossing_wide (an option that left the network) loads when it was off
    and is refused, naming the option, when it was on."""
    from model.network.checkpoint import CheckpointError, load_checkpoint, model_from_checkpoint
    from model.network.config import TrainConfig

    cfg = ModelConfig.for_manifest(data_manifest.load("jaad"), **SMALL)
    torch.manual_seed(0)
    net = build_ptinet(cfg).eval()
    config = TrainConfig(shards="s", out="o", model=cfg).to_dict()
    for wide in (False, True):
        config["model"]["crossing_wide"] = wide
        path = tmp_path / f"wide_{wide}.pt"
        torch.save({"format": "ptinet-checkpoint", "version": 1, "config": config, "epoch": 1,
                    "model": _legacy_keys(net.state_dict())}, path)
        if wide:
            with pytest.raises(CheckpointError, match=r"wide_True.pt: trained with crossing_wide=True \(--crossing-wide, "
                                                      r"a linear crossing logit .*\), an option this ptinet no longer has"):
                load_checkpoint(path)
        else:
            model, _ = model_from_checkpoint(load_checkpoint(path))
            batch = fake_batch(cfg)
            assert torch.equal(model(batch, horizon=5)["boxes"], net(batch, horizon=5)["boxes"])
