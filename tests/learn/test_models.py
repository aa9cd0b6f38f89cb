"""Architectures: shapes, structure, parameter and FLOP counts against hand computation."""

from __future__ import annotations

import pytest

pytest.importorskip("torch", reason="torch (the `train` extra) is not installed")

import torch

from onboard_agent.errors import UserError
from onboard_agent.learn.models import (
    BasicBlock,
    build_collision_model,
    build_flow_model,
    flops,
    parameter_count,
)
from onboard_agent.radar.profile import (
    FLOW_MODELS,
    MIN_HEATMAP_SIDE,
    available_profiles,
    load_profile,
)


@pytest.mark.parametrize("arch", FLOW_MODELS)
def test_flow_output_shape_at_min_side_and_profile_sizes(arch: str) -> None:
    model = build_flow_model(arch).eval()
    side = MIN_HEATMAP_SIDE[arch]
    with torch.no_grad():
        assert model(torch.rand(3, 2, side, side)).shape == (3, 2)
        for name in available_profiles():
            assert model(torch.rand(1, *load_profile(name).heatmap_shape)).shape == (1, 2)


def test_blocks_per_architecture() -> None:
    counts = {a: sum(isinstance(m, BasicBlock) for m in build_flow_model(a).modules())
              for a in FLOW_MODELS}
    assert counts == {"resnet18": 8, "mini": 4, "micro": 2, "nano": 1}
    assert build_flow_model("micro").fc.in_features == 128
    assert build_flow_model("nano").fc.in_features == 64
    assert build_flow_model("mini").fc.in_features == 512


def test_nano_counts_match_hand_computation() -> None:
    # stem 7x7 conv 2->64, one BasicBlock 64->64 (two 3x3 convs, identity), fc 64->2.
    params = 2 * 49 * 64 + 2 * 64 + 2 * (64 * 9 * 64 + 2 * 64) + 64 * 2 + 2
    assert parameter_count(build_flow_model("nano")) == params
    # FLOPs at 2x24x24: conv1 -> 12x12, max-pool -> 6x6, block at 6x6, fc (2 per MAC).
    expect = 2 * (2 * 49 * 64 * 144) + 2 * 2 * (64 * 9 * 64 * 36) + 2 * 64 * 2
    assert flops(build_flow_model("nano"), (2, 24, 24)) == expect


def test_resnet18_has_the_standard_trunk_size() -> None:
    # torchvision resnet18 has 11,689,512 params with a 3-channel stem and 1000 classes;
    # a 2-channel stem saves 49*64 weights and a 2-way head saves 512*998 + 998.
    assert parameter_count(build_flow_model("resnet18")) == 11_689_512 - 49 * 64 - 998 * 513


def test_collision_model_accepts_varied_crop_widths() -> None:
    model = build_collision_model().eval()
    with torch.no_grad():
        assert model(torch.rand(3, 1, 38, 30)).shape == (3, 2)
        assert model(torch.rand(3, 1, 38, 31)).shape == (3, 2)


def test_unknown_architecture_is_a_user_error() -> None:
    with pytest.raises(UserError, match=r"'resnet50'.*resnet18, mini, micro, nano"):
        build_flow_model("resnet50")
