"""Hand-written ResNet18 family for radio flow and collision detection (paper Sec. 4).

Flow networks take a doppler-angle heatmap batch ``(B, 2, M, N)`` (channel 0 = X sub-array,
1 = Y; rows = doppler, columns = angle) and return ``(B, 2)``: the radar's ground velocity
``(vx, vy)`` in m/s in the array frame (architecture.md 4.1).

| name       | trunk                                               | features |
|------------|-----------------------------------------------------|----------|
| resnet18   | stem + 4 stages of 2 BasicBlocks (64/128/256/512)   | 512      |
| mini       | stem + 4 stages of 1 BasicBlock                     | 512      |
| micro      | stem + first 2 stages of ``mini``                   | 128      |
| nano       | stem + first stage of ``mini``                      | 64       |

The stem is a 7x7 stride-2 convolution, batch norm, ReLU and a 3x3 stride-2 max-pool; every
stage after the first halves the resolution. Global average pooling makes the networks
accept any input at least :data:`onboard_agent.radar.profile.MIN_HEATMAP_SIDE` wide.

The collision network takes one Capon range-angle sector crop ``(B, 1, R, A)`` and returns
two logits ``(no obstacle, obstacle)``; its trunk is one of the same architectures.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn
from torch.utils.flop_counter import FlopCounterMode

from onboard_agent.errors import UserError
from onboard_agent.radar.profile import FLOW_MODELS

# Blocks per stage; the stage widths are fixed at 64, 128, 256, 512.
STAGE_BLOCKS: dict[str, tuple[int, ...]] = {
    "resnet18": (2, 2, 2, 2),
    "mini": (1, 1, 1, 1),
    "micro": (1, 1),
    "nano": (1,),
}
STAGE_WIDTHS: tuple[int, ...] = (64, 128, 256, 512)
COLLISION_DEFAULT_ARCH = "micro"


class BasicBlock(nn.Module):
    """Two 3x3 conv + BN layers with an identity (or 1x1 projection) shortcut."""

    def __init__(self, in_ch: int, out_ch: int, stride: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(in_ch, out_ch, 3, stride=stride, padding=1, bias=False)
        self.bn1 = nn.BatchNorm2d(out_ch)
        self.conv2 = nn.Conv2d(out_ch, out_ch, 3, stride=1, padding=1, bias=False)
        self.bn2 = nn.BatchNorm2d(out_ch)
        self.relu = nn.ReLU(inplace=True)
        self.shortcut: nn.Module = nn.Identity()
        if stride != 1 or in_ch != out_ch:
            self.shortcut = nn.Sequential(
                nn.Conv2d(in_ch, out_ch, 1, stride=stride, bias=False), nn.BatchNorm2d(out_ch)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        out = self.relu(self.bn1(self.conv1(x)))
        out = self.bn2(self.conv2(out))
        return self.relu(out + self.shortcut(x))


class ResNet(nn.Module):
    """Stem, ``len(blocks)`` stages of BasicBlocks, global average pool, linear head."""

    def __init__(self, in_channels: int, blocks: Sequence[int], outputs: int) -> None:
        super().__init__()
        if not 1 <= len(blocks) <= len(STAGE_WIDTHS):
            raise ValueError(f"1..{len(STAGE_WIDTHS)} stages, got {len(blocks)}")
        self.stem = nn.Sequential(
            nn.Conv2d(in_channels, 64, 7, stride=2, padding=3, bias=False),
            nn.BatchNorm2d(64),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, stride=2, padding=1),
        )
        stages: list[nn.Module] = []
        in_ch = 64
        for i, n in enumerate(blocks):
            out_ch = STAGE_WIDTHS[i]
            layers = [BasicBlock(in_ch, out_ch, stride=1 if i == 0 else 2)]
            layers += [BasicBlock(out_ch, out_ch, stride=1) for _ in range(n - 1)]
            stages.append(nn.Sequential(*layers))
            in_ch = out_ch
        self.stages = nn.Sequential(*stages)
        self.pool = nn.AdaptiveAvgPool2d(1)
        self.fc = nn.Linear(in_ch, outputs)
        self._init_weights()

    def _init_weights(self) -> None:
        """Kaiming-normal convolutions, unit/zero batch norm, zero last BN of each block.

        Zeroing the second BN of each residual branch starts every block as the identity,
        which makes the small-batch CPU training of the pared-down nets stable.
        """
        for m in self.modules():
            if isinstance(m, nn.Conv2d):
                nn.init.kaiming_normal_(m.weight, mode="fan_out", nonlinearity="relu")
            elif isinstance(m, nn.BatchNorm2d):
                nn.init.ones_(m.weight)
                nn.init.zeros_(m.bias)
        for m in self.modules():
            if isinstance(m, BasicBlock):
                nn.init.zeros_(m.bn2.weight)
        nn.init.normal_(self.fc.weight, std=0.01)
        nn.init.zeros_(self.fc.bias)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.stages(self.stem(x))
        return self.fc(torch.flatten(self.pool(x), 1))


def _check_arch(arch: str) -> None:
    if arch not in STAGE_BLOCKS:
        raise UserError(f"model architecture {arch!r}: must be one of {', '.join(FLOW_MODELS)}")


def build_flow_model(arch: str) -> ResNet:
    """A flow network ``arch`` (``Profile.model``): (B, 2, M, N) -> (B, 2) velocity, m/s."""
    _check_arch(arch)
    return ResNet(in_channels=2, blocks=STAGE_BLOCKS[arch], outputs=2)


def build_collision_model(arch: str = COLLISION_DEFAULT_ARCH) -> ResNet:
    """A collision network: (B, 1, R, A) sector crop -> (B, 2) logits (free, obstacle)."""
    _check_arch(arch)
    return ResNet(in_channels=1, blocks=STAGE_BLOCKS[arch], outputs=2)


def parameter_count(model: nn.Module) -> int:
    """Trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def flops(model: nn.Module, input_shape: tuple[int, ...]) -> int:
    """Floating-point operations (2 per multiply-accumulate) of one forward pass of one
    sample of shape ``input_shape`` (C, H, W), counted by torch's FLOP counter."""
    was_training = model.training
    model.eval()
    counter = FlopCounterMode(display=False)
    with torch.no_grad(), counter:
        model(torch.zeros((1, *input_shape)))
    model.train(was_training)
    return int(counter.get_total_flops())
