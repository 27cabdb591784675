"""``vita-bench import`` and ``vita-bench export``: episode stores to and from other dataset formats."""

from __future__ import annotations

from pathlib import Path

from vita_bench.cli.options import DEFAULT_DATA, task_name

IMPORT_FORMATS = ("robomimic", "lerobot")
FORMAT_HELP = "robomimic: an HDF5 file (data/demo_k/...); lerobot: a LeRobotDataset v3.0 directory"


def cmd_import(args) -> int:
    from vita_bench.fileio import check_apart
    from vita_bench.outputs import claim_dir, is_episode_store

    source = Path(args.file)
    out = check_apart(source, args.out or Path(args.data) / args.task / f"{args.format}-{source.stem}.zarr")
    claim_dir(out, "an episode store", is_episode_store)  # nothing is made (no parent directory) until it succeeds
    if args.format == "robomimic":
        from vita_bench.datasets.robomimic_hdf5 import import_robomimic

        store = import_robomimic(source, args.task, flip_images=not args.upright_images, images=not args.no_images)
    else:
        from vita_bench.datasets.lerobot_v3 import import_lerobot

        store = import_lerobot(source, args.task, images=not args.no_images)
    for key, used in store.attrs["import"].get("substituted", {}).items():
        print(f"note: {source} has no obs/{key}; used obs/{used} in its place (recorded in the store's attrs)")
    store.save(out)
    print(f"imported {store.n_episodes} episodes ({store.n_steps} steps; keys {', '.join(sorted(store.data))}) "
          f"to {out}; train on it with --demos-path {out}")
    return 0


def cmd_export(args) -> int:
    from vita_bench.datasets.store import EpisodeStore
    from vita_bench.fileio import check_apart

    check_apart(args.store, args.out)  # before anything is read: the output must not replace the store
    store = EpisodeStore.load(args.store)
    if args.format == "robomimic":
        from vita_bench.datasets.robomimic_hdf5 import export_robomimic

        path = export_robomimic(store, args.out, flip_images=not args.upright_images)
    else:
        from vita_bench.datasets.lerobot_v3 import export_lerobot

        path = export_lerobot(store, args.out)
    print(f"exported {store.n_episodes} episodes of {args.store} to {path}")
    return 0


def register(sub) -> None:
    """The ``import`` and ``export`` commands."""
    p = sub.add_parser("import", help="a dataset in another format -> episode store (for --demos-path)")
    p.add_argument("format", choices=IMPORT_FORMATS, help=FORMAT_HELP)
    p.add_argument("file", metavar="SOURCE", help="the file (robomimic) or directory (lerobot)")
    p.add_argument("--task", required=True, type=task_name, metavar="TASK",
                   help="the task the demos are of: robomimic's own files are Can or Square; a file or directory "
                        "`vita-bench export` wrote is of the task of its store (any task)")
    p.add_argument("--out", default=None,
                   help="store path (default DATA/TASK/<format>-<file name>.zarr); only an episode store is "
                        "replaced there, never another file or non-empty directory")
    p.add_argument("--data", default=DEFAULT_DATA, help="root of the demo stores (default ./data)")
    p.add_argument("--no-images", action="store_true", help="leave the camera images out")
    p.add_argument("--upright-images", action="store_true",
                   help="robomimic: the file's images are upright (default: robosuite's OpenGL convention, "
                        "flipped on import)")
    p.set_defaults(func=cmd_import)
    p = sub.add_parser("export", help="episode store -> a dataset in another format")
    p.add_argument("format", choices=IMPORT_FORMATS, help=FORMAT_HELP)
    p.add_argument("store", metavar="STORE", help="an episode store (.zarr)")
    p.add_argument("--out", required=True,
                   help="output file (robomimic) or directory (lerobot); only what an earlier export wrote is "
                        "replaced there (or an empty directory), never another file or directory")
    p.add_argument("--upright-images", action="store_true",
                   help="write upright images (default: robosuite's OpenGL convention, as robomimic's files)")
    p.set_defaults(func=cmd_export)
