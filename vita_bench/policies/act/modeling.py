"""ACT: the Action Chunking Transformer (Zhao et al. 2023), a CVAE, as LeRobot builds it.

Image mode: the ResNet-18 layer-4 feature map (frozen batch norm) is projected by a 1x1 conv and
flattened into tokens with fixed 2-D sinusoidal positions. State mode: the shared state MLP's
512-d output is one token with a learned position. The transformer encoder reads
[latent z, robot state, observation tokens]; the one-layer decoder turns zero queries with
learned positions into the chunk. Positions are added to queries and keys at every layer (DETR
style), never to values; layers are post-norm by default and the decoder ends with a LayerNorm.

The CVAE encoder (training, or whenever actions are given) reads [CLS, state, actions] with a fixed
1-D sinusoidal table and a key-padding mask on padded actions, and gives (mu, log var) of z. Without
actions z = 0. Loss = L1 on unpadded actions (mean over all entries) + kl_weight * KL.
"""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from vita_bench.policies.act.configuration import ACTConfig
from vita_bench.policies.base import Policy, PolicySpec
from vita_bench.policies.common.observers import FEATURE_DIM, ImageObserver, StateObserver

ACTIVATIONS = {"relu": F.relu, "gelu": F.gelu, "glu": F.glu}


class FeatureMapObserver(ImageObserver):
    """The shared image observer (normalization, crop, trunk), stopping at the trunk's feature map
    (B, C, h, w) instead of pooling it (C = 512 for ResNet-18's layer 4)."""

    def __init__(self, spec: PolicySpec, config):
        super().__init__(spec, config, grid=False, pooled=False)  # the map is what ACT attends to
        self.out_shape = (FEATURE_DIM,)

    def forward(self, obs):
        return self.feature_map(obs)


def sinusoid_table_1d(n: int, dim: int) -> torch.Tensor:
    """(n, dim): angle pos / 1e4^(2 floor(j/2) / dim), sin on even channels, cos on odd ones."""
    pos = torch.arange(n, dtype=torch.float64)[:, None]
    j = torch.arange(dim, dtype=torch.float64)[None]
    angle = pos / torch.pow(10000.0, 2 * torch.div(j, 2, rounding_mode="floor") / dim)
    table = torch.where(j.long() % 2 == 0, angle.sin(), angle.cos())
    return table.float()


def sinusoid_table_2d(h: int, w: int, dim: int, temperature: float = 10000.0) -> torch.Tensor:
    """(h * w, dim) DETR-style 2-D positions: dim/2 channels for y, then dim/2 for x.

    Positions (1..h)/h and (1..w)/w are scaled by 2 pi; within each half, sin and cos interleave.
    """
    half = dim // 2
    eps = 1e-6
    y = torch.arange(1, h + 1, dtype=torch.float32) / (h + eps) * 2 * math.pi
    x = torch.arange(1, w + 1, dtype=torch.float32) / (w + eps) * 2 * math.pi
    freq = temperature ** (2 * (torch.arange(half, dtype=torch.float32) // 2) / half)

    def enc(p):  # (n,) -> (n, half)
        a = p[:, None] / freq
        return torch.stack([a[:, 0::2].sin(), a[:, 1::2].cos()], dim=-1).flatten(1)

    py, px = enc(y), enc(x)
    return torch.cat([py[:, None].expand(h, w, half), px[None].expand(h, w, half)], dim=-1).reshape(h * w, dim)


class EncoderLayer(nn.Module):
    def __init__(self, cfg: ACTConfig):
        super().__init__()
        d = cfg.dim_model
        self.self_attn = nn.MultiheadAttention(d, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.linear1, self.linear2 = nn.Linear(d, cfg.dim_feedforward), nn.Linear(cfg.dim_feedforward, d)
        self.norm1, self.norm2 = nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop, self.drop1, self.drop2 = (nn.Dropout(cfg.dropout) for _ in range(3))
        self.act = ACTIVATIONS[cfg.activation]
        self.pre_norm = cfg.pre_norm

    def forward(self, x, pos, key_padding_mask=None):
        skip = x
        if self.pre_norm:
            x = self.norm1(x)
        qk = x + pos
        x = skip + self.drop1(self.self_attn(qk, qk, x, key_padding_mask=key_padding_mask, need_weights=False)[0])
        if self.pre_norm:
            skip, x = x, self.norm2(x)
        else:
            x = self.norm1(x)
            skip = x
        x = skip + self.drop2(self.linear2(self.drop(self.act(self.linear1(x)))))
        return x if self.pre_norm else self.norm2(x)


class Encoder(nn.Module):
    def __init__(self, cfg: ACTConfig, n_layers: int):
        super().__init__()
        self.layers = nn.ModuleList(EncoderLayer(cfg) for _ in range(n_layers))
        self.norm = nn.LayerNorm(cfg.dim_model) if cfg.pre_norm else nn.Identity()

    def forward(self, x, pos, key_padding_mask=None):
        for layer in self.layers:
            x = layer(x, pos, key_padding_mask)
        return self.norm(x)


class DecoderLayer(nn.Module):
    def __init__(self, cfg: ACTConfig):
        super().__init__()
        d = cfg.dim_model
        self.self_attn = nn.MultiheadAttention(d, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.cross_attn = nn.MultiheadAttention(d, cfg.n_heads, dropout=cfg.dropout, batch_first=True)
        self.linear1, self.linear2 = nn.Linear(d, cfg.dim_feedforward), nn.Linear(cfg.dim_feedforward, d)
        self.norm1, self.norm2, self.norm3 = nn.LayerNorm(d), nn.LayerNorm(d), nn.LayerNorm(d)
        self.drop, self.drop1, self.drop2, self.drop3 = (nn.Dropout(cfg.dropout) for _ in range(4))
        self.act = ACTIVATIONS[cfg.activation]
        self.pre_norm = cfg.pre_norm

    def forward(self, x, memory, query_pos, memory_pos):
        skip = x
        if self.pre_norm:
            x = self.norm1(x)
        qk = x + query_pos
        x = skip + self.drop1(self.self_attn(qk, qk, x, need_weights=False)[0])
        if self.pre_norm:
            skip, x = x, self.norm2(x)
        else:
            x = self.norm1(x)
            skip = x
        x = skip + self.drop2(self.cross_attn(x + query_pos, memory + memory_pos, memory, need_weights=False)[0])
        if self.pre_norm:
            skip, x = x, self.norm3(x)
        else:
            x = self.norm2(x)
            skip = x
        x = skip + self.drop3(self.linear2(self.drop(self.act(self.linear1(x)))))
        return x if self.pre_norm else self.norm3(x)


class Decoder(nn.Module):
    def __init__(self, cfg: ACTConfig):
        super().__init__()
        self.layers = nn.ModuleList(DecoderLayer(cfg) for _ in range(cfg.n_decoder_layers))
        self.norm = nn.LayerNorm(cfg.dim_model)

    def forward(self, x, memory, query_pos, memory_pos):
        for layer in self.layers:
            x = layer(x, memory, query_pos, memory_pos)
        return self.norm(x)


class ACTPolicy(Policy):
    name = "act"
    config_class = ACTConfig

    def __init__(self, config: ACTConfig, spec: PolicySpec):
        super().__init__(config, spec)
        d, S, D, T = config.dim_model, spec.state_dim, spec.action_dim, spec.horizon
        self.image_mode = spec.obs_mode == "image"
        self.observer = FeatureMapObserver(spec, config) if self.image_mode else StateObserver(spec, config)
        # CVAE encoder
        if config.use_vae:
            self.vae_cls = nn.Embedding(1, d)
            self.vae_state_proj = nn.Linear(S, d)
            self.vae_action_proj = nn.Linear(D, d)
            self.vae_encoder = Encoder(config, config.n_vae_encoder_layers)
            self.vae_latent_proj = nn.Linear(d, 2 * config.latent_dim)
            self.register_buffer("vae_pos", sinusoid_table_1d(2 + T, d)[None], persistent=False)
        # transformer encoder inputs
        self.latent_proj = nn.Linear(config.latent_dim, d)
        self.state_proj = nn.Linear(S, d)
        if self.image_mode:
            self.obs_proj = nn.Conv2d(self.observer.feature_channels, d, kernel_size=1)
            self.pos_1d = nn.Embedding(2, d)
        else:
            self.obs_proj = nn.Linear(self.observer.out_dim, d)
            self.pos_1d = nn.Embedding(3, d)
        self.encoder = Encoder(config, config.n_encoder_layers)
        self.decoder = Decoder(config)
        self.query_pos = nn.Embedding(T, d)
        self.action_head = nn.Linear(d, D)
        for module in (self.encoder, self.decoder):
            for p in module.parameters():
                if p.dim() > 1:
                    nn.init.xavier_uniform_(p)
        self._pos_2d: dict = {}

    # -- interface pieces ------------------------------------------------------------------
    def conditioning_modules(self):
        """What injects the observation: its input projections, the transformer encoder that
        builds the memory, and the decoder's cross-attention to it."""
        cross = [m for layer in self.decoder.layers for m in (layer.cross_attn, layer.norm2)]
        return [self.state_proj, self.obs_proj, self.pos_1d, self.encoder, *cross]

    def encode_observation(self, obs):
        return {"state": obs["state"], "visual": self.observer(obs)}

    def _image_pos(self, h: int, w: int, ref: torch.Tensor) -> torch.Tensor:
        key = (h, w, ref.device, ref.dtype)
        if key not in self._pos_2d:
            self._pos_2d[key] = sinusoid_table_2d(h, w, self.config.dim_model).to(ref)
        return self._pos_2d[key]

    def forward_chunk(self, features, actions=None, is_pad=None):
        """Chunk (B, T, D) and, when actions are given, the CVAE posterior (mu, log var)."""
        cfg = self.config
        state, visual = features["state"], features["visual"]
        B = state.shape[0]
        mu = logvar = None
        if cfg.use_vae and actions is not None:
            tokens = torch.cat([self.vae_cls.weight.expand(B, 1, -1), self.vae_state_proj(state).unsqueeze(1),
                                self.vae_action_proj(actions)], dim=1)
            pad = torch.zeros(B, 2 + actions.shape[1], dtype=torch.bool, device=state.device)
            if is_pad is not None:
                pad[:, 2:] = is_pad
            cls = self.vae_encoder(tokens, self.vae_pos, key_padding_mask=pad)[:, 0]
            mu, logvar = self.vae_latent_proj(cls).chunk(2, dim=-1)
            z = mu + (0.5 * logvar).exp() * torch.randn_like(mu)
        else:
            z = state.new_zeros(B, cfg.latent_dim)
        head = [self.latent_proj(z).unsqueeze(1), self.state_proj(state).unsqueeze(1)]
        if self.image_mode:
            obs_tokens = self.obs_proj(visual).flatten(2).transpose(1, 2)  # (B, h*w, d)
            pos = torch.cat([self.pos_1d.weight, self._image_pos(*visual.shape[-2:], obs_tokens)], dim=0)
        else:
            obs_tokens = self.obs_proj(visual).unsqueeze(1)
            pos = self.pos_1d.weight
        tokens = torch.cat([*head, obs_tokens], dim=1)
        pos = pos.unsqueeze(0)
        memory = self.encoder(tokens, pos)
        queries = memory.new_zeros(B, self.spec.horizon, cfg.dim_model)
        out = self.decoder(queries, memory, self.query_pos.weight.unsqueeze(0), pos)
        return self.action_head(out), mu, logvar

    def predict_from_features(self, features):
        return self.forward_chunk(features)[0]

    def compute_loss(self, batch):
        actions = batch["action"]
        is_pad = batch.get("action_is_pad")
        pred, mu, logvar = self.forward_chunk(self.encode_observation(batch), actions, is_pad)
        err = (pred - actions).abs()
        if is_pad is not None:
            err = err * (~is_pad).unsqueeze(-1)
        l1 = err.mean()
        terms = {"l1": l1}
        loss = l1
        if mu is not None:
            kl = (-0.5 * (1 + logvar - mu.pow(2) - logvar.exp())).sum(-1).mean()
            terms["kl"] = kl
            loss = loss + self.config.kl_weight * kl
        return loss, {k: float(v.detach()) for k, v in terms.items()}
