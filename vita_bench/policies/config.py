"""Configuration fields shared by every policy: optimization and the observation encoder.

Each policy's config dataclass subclasses :class:`PolicyConfig` and adds its own fields; the
defaults are the paper's hyperparameters. ``presets`` maps a preset name to field overrides (the
``cpu`` preset shrinks the networks for quick runs on a laptop-class CPU).
"""

from __future__ import annotations

import dataclasses
import json
import typing
from dataclasses import dataclass
from typing import Any, ClassVar

from vita_bench.errors import UsageError


@dataclass
class PolicyConfig:
    # optimizer (paper: AdamW 1e-4, betas (0.95, 0.999), wd 1e-6, 500 warm-up steps, cosine, clip 1)
    optimizer: str = "adamw"
    lr: float = 1e-4
    backbone_lr_scale: float = 1.0
    betas: tuple[float, float] = (0.95, 0.999)
    eps: float = 1e-8
    weight_decay: float = 1e-6
    warmup_steps: int = 500
    grad_clip_norm: float = 1.0
    ema: bool = True
    ema_max_decay: float = 0.9999
    # observation encoder
    backbone_weights: str | None = None
    """``None`` (train from scratch), ``"imagenet"`` (torchvision's weights API) or a file path."""
    eval_crop: str = "random"
    """``"random"`` as the reference code does at evaluation, or ``"center"``."""
    state_hidden_dim: int = 512
    """Width of the state MLP encoder (state mode)."""

    presets: ClassVar[dict[str, dict[str, Any]]] = {}

    def __post_init__(self) -> None:
        self.validate()

    def validate(self) -> None:
        """Refuse a value the policy cannot run with, before any demo or training starts.

        Subclasses extend it (call ``super().validate()``) with :func:`check_choice`,
        :func:`check_positive` and :func:`check_nonnegative`.
        """
        check_choice(self, "optimizer", OPTIMIZER_NAMES)
        check_choice(self, "eval_crop", ("random", "center"))
        check_positive(self, "lr", "eps", "state_hidden_dim")
        check_nonnegative(self, "backbone_lr_scale", "weight_decay", "warmup_steps", "grad_clip_norm")
        if not 0.0 <= self.ema_max_decay <= 1.0:
            raise UsageError(f"bad value {self.ema_max_decay!r} for ema_max_decay: expected a number in [0, 1]")


OPTIMIZER_NAMES = ("adamw", "adam")


def check_choice(config: Any, name: str, valid: tuple[str, ...]) -> None:
    value = getattr(config, name)
    if value not in valid:
        raise UsageError(f"bad value {value!r} for {name}; valid values: {', '.join(valid)}")


def _check_each(config: Any, names: tuple[str, ...], ok, expected: str) -> None:
    for name in names:
        value = getattr(config, name)
        values = value if isinstance(value, tuple) else (value,)
        if not all(ok(v) for v in values):
            raise UsageError(f"bad value {value!r} for {name}: expected {expected}")


def check_positive(config: Any, *names: str) -> None:
    _check_each(config, names, lambda v: v > 0, "a number > 0")


def check_nonnegative(config: Any, *names: str) -> None:
    _check_each(config, names, lambda v: v >= 0, "a number >= 0")


def _coerce(value: str, annotation: Any, key: str) -> Any:
    """Parse a ``--set key=value`` string into the field's type."""
    if isinstance(annotation, str):
        annotation = eval(annotation, vars(typing))  # noqa: S307 - dataclass annotations are ours
    origin = typing.get_origin(annotation)
    args = typing.get_args(annotation)
    if origin is typing.Union or type(annotation).__name__ == "UnionType":
        if value.lower() in ("none", "null"):
            return None
        for arg in args:
            if arg is type(None):
                continue
            try:
                return _coerce(value, arg, key)
            except UsageError:
                continue
        raise UsageError(f"bad value {value!r} for {key}")
    if origin is tuple:
        parts = [p for p in value.strip("()[] ").split(",") if p.strip()]
        inner = args[0] if args else str
        return tuple(_coerce(p.strip(), inner, key) for p in parts)
    try:
        if annotation is bool:
            if value.lower() in ("1", "true", "yes", "on"):
                return True
            if value.lower() in ("0", "false", "no", "off"):
                return False
            raise ValueError(value)
        if annotation in (int, float, str):
            return annotation(value)
    except ValueError:
        raise UsageError(f"bad value {value!r} for {key}: expected {annotation.__name__}") from None
    return value


def build_config(config_class: type, preset: str | None = None, overrides: dict[str, str] | None = None):
    """A config from its defaults, then a named preset, then ``key=value`` string overrides."""
    values: dict[str, Any] = {}
    if preset:
        presets = getattr(config_class, "presets", {})
        if preset not in presets:
            valid = ", ".join(sorted(presets)) or "none"
            raise UsageError(f"unknown preset {preset!r} for {config_class.__name__}; valid presets: {valid}")
        values.update(presets[preset])
    fields = {f.name: f for f in dataclasses.fields(config_class)}
    hints = typing.get_type_hints(config_class)
    for key, raw in (overrides or {}).items():
        if key not in fields:
            raise UsageError(f"unknown config field {key!r}; valid fields: {', '.join(sorted(fields))}")
        values[key] = _coerce(raw, hints[key], key)
    return config_class(**values)


def canonical_overrides(config_class: type, preset: str | None, config) -> tuple[tuple[str, str], ...]:
    """The fields of ``config`` that differ from the preset's (or the defaults'), as sorted
    ``(name, JSON value)`` pairs: one spelling for each distinct configuration."""
    base = dataclasses.asdict(build_config(config_class, preset))
    resolved = dataclasses.asdict(config)
    text = {k: v if isinstance(v, str) else json.dumps(v) for k, v in resolved.items()}
    return tuple((k, text[k]) for k in sorted(resolved) if resolved[k] != base[k])


def parse_overrides(pairs: list[str] | None) -> dict[str, str]:
    out = {}
    for pair in pairs or []:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise UsageError(f"bad --set {pair!r}: expected key=value")
        out[key.strip()] = value.strip()
    return out
