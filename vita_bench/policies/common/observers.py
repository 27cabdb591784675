"""Shared observation encoders: an image trunk for images, an MLP for low-dimensional state.

The image observer follows the reference code by default: ResNet-18 with frozen batch-norm
statistics, one random crop offset per batch in training and per episode at evaluation (unless
``eval_crop="center"``), ImageNet pixel normalization, and either a global-average-pooled 512 vector
(concatenated after the state) or a 3x3 grid of 512-d tokens with a projected state token in front.
The config can swap the trunk (``vision_backbone``), the pooling (``vision_pool``) and the crop
offsets (``crop_offsets="sample"``: one per sample, a random-shift augmentation); see
:mod:`vita_bench.policies.common.vision`.

With ``frozen_backbone`` the trunk sees the whole frame and the crop moves on its feature map
(the same share of it), so the maps of the demo frames can be computed once
(:meth:`ImageObserver.encode_frames`, :mod:`vita_bench.training.feature_cache`) and a training
batch can carry them as ``features`` instead of ``image``: both give the same output.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from vita_bench.errors import UsageError
from vita_bench.policies import noise
from vita_bench.policies.base import PolicySpec
from vita_bench.policies.common.vision import SpatialSoftmax, crop_rows, make_trunk
from vita_bench.policies.config import PolicyConfig

IMAGENET_MEAN = (0.485, 0.456, 0.406)
IMAGENET_STD = (0.229, 0.224, 0.225)
FEATURE_DIM = 512


def _pooling(config: PolicyConfig, channels: int) -> nn.Module | None:
    """Feature map -> 512 features; ``None`` where the plain global average already is (ResNet-18).
    A trunk narrower than 512 channels is projected, so the heads see the paper's widths."""
    if config.vision_pool == "spatial_softmax":
        return nn.Sequential(SpatialSoftmax(channels, config.spatial_keypoints),
                             nn.Linear(2 * config.spatial_keypoints, FEATURE_DIM))
    if channels != FEATURE_DIM:
        return nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten(), nn.Linear(channels, FEATURE_DIM))
    return None


class ImageObserver(nn.Module):
    """Image (+ state) -> vector (B, S + 512) or grid tokens (B, 1 + 9, 512).

    ``pooled=False`` builds no pooling (a subclass that uses the feature map itself, as ACT's does)."""

    def __init__(self, spec: PolicySpec, config: PolicyConfig, grid: bool = False, pooled: bool = True):
        super().__init__()
        if spec.image_shape is None:
            raise ValueError("the image observer needs spec.image_shape")
        self.grid = grid
        self.crop_shape = spec.crop_shape or spec.image_shape[1:]
        self.spec_image_shape = tuple(spec.image_shape[1:])
        self.eval_crop = config.eval_crop
        self.per_sample_crops = config.crop_offsets == "sample"
        self.backbone, self.feature_channels = make_trunk(config)
        self.frozen = config.frozen_backbone
        if self.frozen:
            self.backbone.requires_grad_(False)
        # a pretrained trunk expects the input range it was trained on (ImageNet mean/std by default)
        mean = getattr(self.backbone, "input_mean", IMAGENET_MEAN)
        std = getattr(self.backbone, "input_std", IMAGENET_STD)
        self.register_buffer("mean", torch.tensor(mean).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(std).view(1, 3, 1, 1), persistent=False)
        if grid and config.vision_pool != "avg":
            raise UsageError("the grid variants pool the feature map into 3x3 tokens: use vision_pool=avg")
        c = self.feature_channels
        self.pool = _pooling(config, c) if pooled and not grid else None
        self.project = nn.Conv2d(c, FEATURE_DIM, 1) if grid and c != FEATURE_DIM else None
        if grid:
            self.state_token = nn.Linear(spec.state_dim, FEATURE_DIM)
            self.out_shape: tuple[int, ...] = (10, FEATURE_DIM)
        else:
            self.out_shape = (spec.state_dim + FEATURE_DIM,)

    @property
    def out_dim(self) -> int:
        return self.out_shape[-1]

    def crop(self, image: torch.Tensor, shape: tuple[int, int] | None = None) -> torch.Tensor:
        """``image`` (or a feature map) cropped to ``shape`` (default: the spec's crop shape)."""
        h, w = shape or self.crop_shape
        H, W = image.shape[-2:]
        if (h, w) == (H, W):
            return image
        if not (self.training or self.eval_crop == "random"):
            top, left = (H - h) // 2, (W - w) // 2
            return image[..., top : top + h, left : left + w]
        rows = image.shape[0]  # not len(): that would fix the batch size of a traced graph
        tops, lefts = noise.randint(H - h + 1, rows), noise.randint(W - w + 1, rows)
        if tops is not None:  # evaluation: each episode's crops come from its own stream
            return crop_rows(image, torch.as_tensor(tops), torch.as_tensor(lefts), h, w)
        if self.per_sample_crops and self.training:
            n = len(image)
            return crop_rows(image, torch.randint(0, H - h + 1, (n,)), torch.randint(0, W - w + 1, (n,)), h, w)
        top = int(torch.randint(0, H - h + 1, (1,)))
        left = int(torch.randint(0, W - w + 1, (1,)))
        return image[..., top : top + h, left : left + w]

    def feature_map(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        """The trunk's (B, C, h', w') map of the normalized, cropped image; with a frozen trunk, the
        crop of the whole frame's map (``obs["features"]`` when the batch carries it)."""
        if not self.frozen:
            return self.trunk_map(obs["image"])
        return self.crop_map(obs["features"] if "features" in obs else self.encode_frames(obs["image"]))

    def trunk_map(self, image: torch.Tensor) -> torch.Tensor:
        """The cropped map of frames (B, 3, H, W) in [0, 1] with gradients through the trunk, frozen
        or not (the trunk's privileged pretraining trains it so)."""
        if not self.frozen:
            return self.backbone(self.crop(self.normalize(image)))
        return self.crop_map(self.backbone(self.normalize(image)))

    def normalize(self, image: torch.Tensor) -> torch.Tensor:
        """Frames in [0, 1] -> the input range the trunk was trained on."""
        return (image - self.mean) / self.std

    def crop_map(self, fmap: torch.Tensor) -> torch.Tensor:
        """A whole frame's map cropped to the crop's share of it (a frozen trunk's crop)."""
        return self.crop(fmap, self.feature_crop_shape(fmap.shape[-2:]))

    def pooled(self, fmap: torch.Tensor) -> torch.Tensor:
        """A feature map -> the image features (B, 512) the vector mode concatenates after the state
        (the channel mean where the observer has no pooling of its own)."""
        return self.pool(fmap) if self.pool is not None else fmap.mean(dim=(2, 3))

    @torch.no_grad()
    def encode_frames(self, image: torch.Tensor) -> torch.Tensor:
        """The frozen trunk's map of whole frames (B, 3, H, W) in [0, 1]: what the feature cache stores."""
        return self.backbone(self.normalize(image))

    def feature_crop_shape(self, map_shape) -> tuple[int, int]:
        """The crop's share of the frame, applied to a map of ``map_shape`` (at least one cell)."""
        (h, w), (H, W) = self.crop_shape, self.spec_image_shape
        return max(1, round(map_shape[0] * h / H)), max(1, round(map_shape[1] * w / W))

    def forward(self, obs: dict[str, torch.Tensor]) -> torch.Tensor:
        fmap = self.feature_map(obs)
        state = obs["state"]
        if self.grid:
            if self.project is not None:
                fmap = self.project(fmap)
            tokens = F.adaptive_avg_pool2d(fmap, 3).flatten(2).transpose(1, 2)
            return torch.cat([self.state_token(state).unsqueeze(1), tokens], dim=1)
        return torch.cat([state, self.pooled(fmap)], dim=-1)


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
