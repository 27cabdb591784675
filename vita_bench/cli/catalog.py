"""``vita-bench tasks`` and ``vita-bench policies``: what is registered."""

from __future__ import annotations

TASK_COLUMNS = ["task", "family", "id", "action", "state", "env state", "fps", "steps", "camera", "image",
                "paper demos", "default budget", "CPU image recipe", "CPU state recipe"]


def task_table() -> list[str]:
    """The registered tasks as a Markdown table (the README's "Tasks" table is this output)."""
    from vita_bench.envs import TASKS

    lines = ["| " + " | ".join(TASK_COLUMNS) + " |", "|" + "---|" * len(TASK_COLUMNS)]
    for spec in TASKS.values():
        h, w = spec.image_size
        cells = [spec.name, spec.family, f"`{spec.gym_id}`", spec.action_dim, spec.state_dim, spec.env_state_dim,
                 f"{round(spec.fps, 2):g}", spec.max_episode_steps, spec.camera, f"{h}x{w}", spec.paper_demos,
                 spec.default_train_steps,
                 "{}x{}, ".format(*spec.camera_size("cpu")) + spec.image_recipe.describe(spec.paper_demos),
                 spec.state_recipe.describe(spec.paper_demos)]
        lines.append("| " + " | ".join(map(str, cells)) + " |")
    return lines


def cmd_tasks(args) -> int:
    print("\n".join(task_table()))
    return 0


def show_policy(name: str) -> list[str]:
    """``policies --show NAME``: a policy's chunking, variants, presets and config fields."""
    import dataclasses
    import typing

    from vita_bench.policies.cards import policy_cards
    from vita_bench.policies.config import field_docs
    from vita_bench.policies.registry import load_policy_class

    policy_class = load_policy_class(name)
    card = policy_cards(use_cache=False)[name]
    config = policy_class.config_class
    lines = [f"{name}: {card.target} ({card.distribution})", f"  {card.summary}",
             f"  chunks: {policy_class.horizon} actions predicted, {policy_class.n_action_steps} executed; "
             f"{policy_class.normalization} normalization"]
    defaults = config()
    variants = getattr(config, "variants", ())
    if variants:
        lines.append("  variants (--set variant=NAME): "
                     + ", ".join(v + (" (default)" if v == defaults.variant else "") for v in variants))
    presets = getattr(config, "presets", {})
    lines.append("  presets (--preset NAME):" + ("" if presets else " none"))
    for preset, values in sorted(presets.items()):
        lines.append(f"    {preset}: " + ", ".join(f"{k}={v}" for k, v in values.items()))
    docs = field_docs(config)
    hints = typing.get_type_hints(config)
    lines.append(f"  config fields ({config.__name__}; --set NAME=VALUE):")
    for f in dataclasses.fields(config):
        hint = hints.get(f.name)
        kind = hint.__name__ if isinstance(hint, type) else str(hint).replace("typing.", "")
        lines.append(f"    {f.name}: {kind} = {getattr(defaults, f.name)!r}")
        if f.name in docs:
            lines.append(f"        {docs[f.name]}")
    return lines


def cmd_policies(args) -> int:
    from vita_bench.policies.cards import policy_cards

    if args.show:
        print("\n".join(show_policy(args.show)))
        return 0
    cards = policy_cards()
    for name, card in cards.items():
        if card.error:
            print(f"{name:<10} BROKEN  {card.target} ({card.distribution}): {card.error}")
        else:
            print(f"{name:<10} ok      {card.target} ({card.distribution})" + (f"  {card.summary}" if card.summary else ""))
    if not cards:
        print("no policies registered in the entry-point group vita_bench.policies")
    return 0


def register(sub) -> None:
    """The ``tasks`` and ``policies`` commands."""
    p = sub.add_parser("tasks", help="list the registered tasks (dimensions, camera, default training budget)",
                       description="The registered tasks as a Markdown table.")
    p.set_defaults(func=cmd_tasks)
    p = sub.add_parser("policies", help="list the registered policies (and broken plugins), or show one",
                       description="The registered policies and plugins (broken ones with why), or one "
                                   "policy's variants, presets and config fields.")
    p.add_argument("--show", metavar="NAME", default=None,
                   help="show this policy's chunking, variants, presets and config fields with defaults "
                        "(default: none, list all)")
    p.set_defaults(func=cmd_policies)
