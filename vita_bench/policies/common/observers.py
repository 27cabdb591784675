"""Shared observation encoders: ResNet-18 for images, an MLP for low-dimensional state.

The image observer follows the reference code: ResNet-18 with frozen batch-norm statistics, one
random crop offset per batch in training and per episode at evaluation (unless
``eval_crop="center"``), ImageNet pixel normalization, and either a global-average-pooled 512 vector
(concatenated after the state) or a 3x3 grid of 512-d tokens with a projected state token in front.
"""

from __future__ import annotations

from pathlib import Path

import torch
import torch.nn.functional as F
import torchvision
from torch import nn
from torchvision.ops.misc import FrozenBatchNorm2d

from vita_bench.errors import UsageError
from vita_bench.policies import noise
from vita_bench.policies.base import PolicySpec
from vita_bench.policies.config import PolicyConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
FEATURE_DIM = 512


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


class ImageObserver(nn.Module):
    """Image (+ state) -> vector (B, S + 512) or grid tokens (B, 1 + 9, 512)."""

    def __init__(self, spec: PolicySpec, config: PolicyConfig, grid: bool = False):
        super().__init__()
        if spec.image_shape is None:
            raise ValueError("the image observer needs spec.image_shape")
        self.grid = grid
        self.crop_shape = spec.crop_shape or spec.image_shape[1:]
        self.eval_crop = config.eval_crop
        self.backbone = resnet18_trunk(config.backbone_weights)
        self.register_buffer("mean", torch.tensor(IMAGENET_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(IMAGENET_STD).view(1, 3, 1, 1), persistent=False)
        if grid:
            self.state_token = nn.Linear(spec.state_dim, FEATURE_DIM)
            self.out_shape: tuple[int, ...] = (10, FEATURE_DIM)
        else:
            self.out_shape = (spec.state_dim + FEATURE_DIM,)

    @property
    def out_dim(self) -> int:
        return self.out_shape[-1]

    def crop(self, image: torch.Tensor) -> torch.Tensor:
        h, w = self.crop_shape
        H, W = image.shape[-2:]
        if (h, w) == (H, W):
            return image
        if not (self.training or self.eval_crop == "random"):
            top, left = (H - h) // 2, (W - w) // 2
            return image[..., top : top + h, left : left + w]
        tops, lefts = noise.randint(H - h + 1, len(image)), noise.randint(W - w + 1, len(image))
        if tops is not None:  # evaluation: each episode's crops come from its own stream
            return torch.stack([row[:, t : t + h, x : x + w] for row, t, x in zip(image, tops, lefts)])
        top = int(torch.randint(0, H - h + 1, (1,)))
        left = int(torch.randint(0, W - w + 1, (1,)))
        return image[..., top : top + h, left : left + w]

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        image = (obs["image"] - self.mean) / self.std
        fmap = self.backbone(self.crop(image))
        state = obs["state"]
        if self.grid:
            tokens = F.adaptive_avg_pool2d(fmap, 3).flatten(2).transpose(1, 2)
            return torch.cat([self.state_token(state).unsqueeze(1), tokens], dim=1)
        return torch.cat([state, fmap.mean(dim=(2, 3))], dim=-1)


class StateObserver(nn.Module):
    """Low-dimensional state -> 512 features (an MLP), or grid-shaped tokens of the same."""

    def __init__(self, spec: PolicySpec, config: PolicyConfig, grid: bool = False):
        super().__init__()
        hidden = config.state_hidden_dim
        self.grid = grid
        self.net = nn.Sequential(
            nn.Linear(spec.state_dim, hidden), nn.Mish(), nn.Linear(hidden, FEATURE_DIM * (10 if grid else 1))
        )
        self.out_shape = (10, FEATURE_DIM) if grid else (FEATURE_DIM,)

    @property
    def out_dim(self) -> int:
        return self.out_shape[-1]

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        out = self.net(obs["state"])
        return out.view(-1, *self.out_shape) if self.grid else out


def make_observer(spec: PolicySpec, config: PolicyConfig, grid: bool = False) -> nn.Module:
    cls = ImageObserver if spec.obs_mode == "image" else StateObserver
    return cls(spec, config, grid=grid)
