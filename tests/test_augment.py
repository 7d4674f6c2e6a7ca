"""Mirror augmentation: boxes, frames, flow and side-named context columns of the chosen windows only."""
import pytest
import torch

from model.training.augment import mirror


def batch():
    g = torch.Generator().manual_seed(0)
    return {
        "obs_boxes": torch.tensor([[[10.0, 5, 30, 50]], [[100.0, 5, 140, 60]]]),
        "future_boxes": torch.tensor([[[12.0, 5, 32, 50]], [[float("nan")] * 4]]),
        "image_size": torch.tensor([[200.0, 100], [400.0, 300]]),
        "frames": torch.randint(0, 255, (2, 1, 3, 4, 3), generator=g, dtype=torch.uint8),
        "flow": torch.randn(2, 1, 2, 3, 4, generator=g),
        "index": torch.tensor([0, 1]),
    }


def test_mirror_flips_only_the_chosen_windows():
    b = batch()
    out = mirror(b, torch.tensor([True, False]))
    assert out["obs_boxes"][0, 0].tolist() == [170.0, 5, 190, 50]  # x -> 200 - x, x1 and x2 swapped
    assert out["future_boxes"][0, 0].tolist() == [168.0, 5, 188, 50]
    assert torch.equal(out["obs_boxes"][1], b["obs_boxes"][1]) and torch.isnan(out["future_boxes"][1]).all()
    assert torch.equal(out["frames"][0], b["frames"][0].flip(2)) and torch.equal(out["frames"][1], b["frames"][1])
    assert torch.equal(out["flow"][0, :, 0], -b["flow"][0, :, 0].flip(-1))
    assert torch.equal(out["flow"][0, :, 1], b["flow"][0, :, 1].flip(-1))
    assert torch.equal(out["flow"][1], b["flow"][1])
    twice = mirror(out, torch.tensor([True, False]))
    for key in ("obs_boxes", "frames", "flow"):
        assert torch.allclose(twice[key].float(), b[key].float())


def test_mirror_wants_one_flag_per_window():
    with pytest.raises(ValueError, match=r"expected one flag per window, shape \(2,\), got \(3,\)"):
        mirror(batch(), torch.tensor([True, False, True]))


def test_mirroring_is_refused_where_ego_columns_have_a_side():
    import data_manifest
    from model.training.augment import check_mirrorable
    from model.network.config import ModelConfig

    check_mirrorable(ModelConfig.for_manifest(data_manifest.load("jaad")), data_manifest.load("jaad"))
    pie = data_manifest.load("pie")
    with pytest.raises(ValueError, match="pie ego-vehicle group has numeric columns .*yaw"):
        check_mirrorable(ModelConfig.for_manifest(pie), pie)
    check_mirrorable(ModelConfig.for_manifest(pie, use_ego=False), pie)


def test_mirror_swaps_the_columns_named_for_a_side():
    import data_manifest
    from model.training.augment import side_swaps
    from model.network.config import ModelConfig

    jaad = data_manifest.load("jaad")
    assert side_swaps(ModelConfig.for_manifest(jaad), jaad) == {}  # the model reads no side-named column
    swaps = side_swaps(ModelConfig.for_manifest(jaad, use_appearance=True), jaad)
    names = jaad.column_names("appearance")
    assert {(names[i], names[j]) for i, j in swaps["appearance"].columns} == {("pose_left", "pose_right"),
                                                                      ("bag_left_side", "bag_right_side")}
    b = batch()
    b["appearance"] = torch.zeros(2, 1, len(names))
    left = names.index("pose_left")
    b["appearance"][:, 0, left] = 1  # both windows face left
    out = mirror(b, torch.tensor([True, False]), swaps=swaps)
    assert out["appearance"][0, 0, names.index("pose_right")] == 1 and out["appearance"][0, 0, left] == 0
    assert torch.equal(out["appearance"][1], b["appearance"][1])  # not chosen: unchanged


def test_mirror_swaps_the_codes_of_values_named_for_a_side():
    import data_manifest
    from model.training.augment import SideSwaps, side_swaps
    from model.network.config import ModelConfig

    pie = data_manifest.load("pie")
    swaps = side_swaps(ModelConfig.for_manifest(pie, use_ego=False), pie)
    names = pie.column_names("attributes")
    col = names.index("intersection")
    vocab = pie.column("attributes", "intersection").vocab
    left, right, t = vocab.index("T-left"), vocab.index("T-right"), vocab.index("T")
    assert swaps == {"attributes": SideSwaps(values=((col, ((left, right),)),))}  # not gesture's 'rightofway'
    b = batch()
    b["attributes"] = torch.zeros(2, len(names))
    b["attributes"][:, col] = torch.tensor([left, right])
    out = mirror(b, torch.tensor([True, True]), swaps=swaps)
    assert out["attributes"][:, col].tolist() == [right, left]
    b["attributes"][:, col] = torch.tensor([t, float("nan")])  # neither side, and unknown: unchanged
    out = mirror(b, torch.tensor([True, True]), swaps=swaps)
    assert out["attributes"][0, col] == t and torch.isnan(out["attributes"][1, col])
    assert torch.equal(out["attributes"][:, :col], b["attributes"][:, :col])


def test_the_masks_follow_the_batch_device_not_the_flags():
    """The trainer draws the flags on the CPU while the batch may be on CUDA. The ``meta`` device refuses a
    CPU condition in ``torch.where`` as CUDA does (checked first), so a meta batch with CPU flags fails
    if any mask (boxes, frames, flow, side-named context) stays on the CPU. It proves the devices agree,
    not that the CUDA kernels run."""
    b = {k: v.to("meta") for k, v in batch().items()}
    b["appearance"] = torch.zeros(2, 1, 4, device="meta")
    with pytest.raises(RuntimeError, match="device"):
        torch.where(torch.tensor([True, False]).view(-1, 1, 1, 1, 1), b["frames"], b["frames"])
    from model.training.augment import SideSwaps

    out = mirror(b, torch.tensor([True, False]), swaps={"appearance": SideSwaps(columns=((0, 1),))})
    for key in ("obs_boxes", "future_boxes", "frames", "flow", "appearance"):
        assert out[key].device.type == "meta" and out[key].shape == b[key].shape, key


def test_mirror_flips_crops_and_mirrors_the_flow_statistics():
    from pipeline.schema import FLOW_STATS_COLUMNS

    b = batch()
    b["crop"] = torch.randint(0, 255, (2, 1, 32, 32, 3), dtype=torch.uint8)
    stats = torch.arange(12, dtype=torch.float32).view(1, 1, 12).repeat(2, 1, 1)
    b["flow_stats"] = stats
    out = mirror(b, torch.tensor([True, False]))
    assert torch.equal(out["crop"][0], b["crop"][0].flip(2)) and torch.equal(out["crop"][1], b["crop"][1])
    got = dict(zip(FLOW_STATS_COLUMNS, out["flow_stats"][0, 0].tolist()))
    was = dict(zip(FLOW_STATS_COLUMNS, stats[0, 0].tolist()))
    assert got["quad_tl_dx"] == -was["quad_tr_dx"] and got["quad_tl_dy"] == was["quad_tr_dy"]
    assert got["quad_br_dx"] == -was["quad_bl_dx"] and got["box_dx"] == -was["box_dx"]
    assert got["ring_dy"] == was["ring_dy"] and torch.equal(out["flow_stats"][1], stats[1])
    assert torch.equal(mirror(out, torch.tensor([True, False]))["flow_stats"], stats)
