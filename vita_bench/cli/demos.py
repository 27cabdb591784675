"""``vita-bench demos``: scripted demonstrations into an episode store."""

from __future__ import annotations

from vita_bench.cli.context import video_request_from_args
from vita_bench.cli.options import (
    DEFAULT_DATA,
    DEFAULT_DEMO_WORKERS,
    add_video_args,
    camera_list,
    positive_int,
    seed_int,
    task_name,
    task_names,
)


def cmd_demos(args) -> int:
    from vita_bench.datasets.scripted import make_demos
    from vita_bench.envs import get_task
    from vita_bench.runspec import DemoSpec

    demos = DemoSpec(episodes=args.episodes or get_task(args.task).paper_demos, seed=args.seed,
                     images=not args.no_images)
    videos = video_request_from_args(args)
    path = make_demos(args.task, demos, args.data, args.out, cameras=args.cameras, workers=args.workers,
                      progress=not args.quiet)
    print(f"wrote {demos.episodes} episodes to {path}")
    if videos is not None:
        from vita_bench.pipeline import demo_videos

        kept = demo_videos(path, videos)
        print(f"wrote {len(kept)} expert videos to {kept[0].parent if kept else 'nowhere (none selected)'}")
    return 0


def register(sub) -> None:
    """The ``demos`` command."""
    p = sub.add_parser("demos", help="scripted demonstrations -> episode store",
                       description="Run a task's scripted expert and save its successful episodes.")
    p.add_argument("--task", required=True, type=task_name, metavar="TASK",
                   help=f"one of {task_names()} (any letter case)")
    p.add_argument("--episodes", type=positive_int, default=None,
                   help="successful episodes (default: the paper's count, see `vita-bench tasks`)")
    p.add_argument("--seed", type=seed_int, default=0, help="first episode seed")
    p.add_argument("--no-images", action="store_true", help="skip camera images (state-only training)")
    p.add_argument("--cameras", type=camera_list, default=None, metavar="all|NAME,...",
                   help="also store these cameras' images as data/img_<camera> at the task's image size "
                        "(`all`: every camera of the task, listed in docs/data-formats.md; "
                        "default: none, only the policy's camera, as data/img)")
    p.add_argument("--workers", type=positive_int, default=DEFAULT_DEMO_WORKERS,
                   help="expert processes; the store does not depend on it "
                        "(default here: %(default)s, the CPUs, at most 8)")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores")
    p.add_argument("--out", default=None,
                   help="store path (default: DATA/TASK/demos-<N>ep-seed<S>[-state].zarr, where train and "
                        "eval look)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    add_video_args(p, "expert")
    p.set_defaults(func=cmd_demos)
