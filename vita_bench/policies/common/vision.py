"""Image encoders and crops: the paper's ResNet-18, a compact conv net for CPUs, spatial softmax.

A trunk maps (B, 3, h, w) in [0, 1], ImageNet-normalized, to a feature map (B, C, h', w').
``resnet18`` is the reference code's (frozen batch norm, C = 512, stride 32). ``conv`` is a
DrQ/robomimic-sized net for the CPU recipes: 3x3 convolutions with GroupNorm and ReLU, the first
three of stride 2 (C = the last of ``conv_channels``, stride 8). Pooling turns the map into one vector: the global average (the
paper's) or spatial-softmax keypoints (robomimic's), which keep where things are.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torchvision
from torch import nn
from torchvision.ops.misc import FrozenBatchNorm2d

from vita_bench.errors import UsageError


def resnet18_trunk(weights: str | None) -> nn.Sequential:
    """ResNet-18 without its pooling and classifier, batch norm frozen.

    ``weights``: ``None`` (random init), ``"imagenet"`` (torchvision's weights API, which needs
    network access or a populated torch hub cache) or the path of a saved state dict.
    """
    if weights == "imagenet":
        net = torchvision.models.resnet18(
            weights=torchvision.models.ResNet18_Weights.IMAGENET1K_V1, norm_layer=FrozenBatchNorm2d
        )
    else:
        net = torchvision.models.resnet18(weights=None, norm_layer=FrozenBatchNorm2d)
        if weights is not None:
            path = Path(weights)
            if not path.is_file():
                raise UsageError(f"backbone weights file {path} does not exist")
            try:
                state = torch.load(path, map_location="cpu", weights_only=True)
                net.load_state_dict(state, strict=False)
            except Exception as exc:  # torch raises many kinds for a bad file
                raise UsageError(f"backbone weights file {path} is unreadable: {exc}") from exc
    return nn.Sequential(*list(net.children())[:-2])


def conv_trunk(channels: tuple[int, ...]) -> nn.Sequential:
    """3x3 conv -> GroupNorm -> ReLU per entry of ``channels``; the first three halve the size."""
    layers: list[nn.Module] = []
    c_in = 3
    for i, c in enumerate(channels):
        layers += [nn.Conv2d(c_in, c, 3, stride=2 if i < 3 else 1, padding=1, bias=False),
                   nn.GroupNorm(min(8, c), c), nn.ReLU(inplace=True)]
        c_in = c
    return nn.Sequential(*layers)


def make_trunk(config) -> tuple[nn.Module, int]:
    """The config's trunk and its output channels."""
    if config.vision_backbone == "conv":
        if config.backbone_weights is not None:
            raise UsageError("backbone_weights loads ResNet-18 weights; the conv backbone trains from scratch "
                             "(set backbone_weights=none or vision_backbone=resnet18)")
        return conv_trunk(tuple(config.conv_channels)), int(config.conv_channels[-1])
    return resnet18_trunk(config.backbone_weights), 512


class SpatialSoftmax(nn.Module):
    """(B, C, h, w) -> (B, 2K): the expected (x, y) in [-1, 1] of K learned keypoint heat maps."""

    def __init__(self, channels: int, keypoints: int):
        super().__init__()
        self.keypoints = nn.Conv2d(channels, keypoints, 1)

    def forward(self, fmap: torch.Tensor) -> torch.Tensor:
        heat = self.keypoints(fmap)
        b, k, h, w = heat.shape
        attention = heat.flatten(2).softmax(dim=-1).view(b, k, h, w)
        ys = torch.linspace(-1.0, 1.0, h, device=fmap.device, dtype=fmap.dtype)
        xs = torch.linspace(-1.0, 1.0, w, device=fmap.device, dtype=fmap.dtype)
        x = (attention.sum(dim=2) * xs).sum(dim=-1)
        y = (attention.sum(dim=3) * ys).sum(dim=-1)
        return torch.cat([x, y], dim=-1)


def crop_rows(image: torch.Tensor, tops: torch.Tensor, lefts: torch.Tensor, h: int, w: int) -> torch.Tensor:
    """Row i of (B, C, H, W) cropped to (h, w) at (tops[i], lefts[i]), in one gather."""
    rows = (tops.view(-1, 1) + torch.arange(h, device=image.device)).view(-1, 1, h, 1)
    cols = (lefts.view(-1, 1) + torch.arange(w, device=image.device)).view(-1, 1, 1, w)
    batch = torch.arange(image.shape[0], device=image.device).view(-1, 1, 1, 1)
    channel = torch.arange(image.shape[1], device=image.device).view(1, -1, 1, 1)
    return image[batch, channel, rows, cols]
