"""Success parity of an inference runtime against eager fp32 on the same seeded episodes.

    PYTHONPATH=$PWD python scripts/runtime_parity.py --checkpoint runs/PushT/<run>/last.pt --runtime onnx --episodes 200

Prints how many per-episode outcomes agree, the differing episodes with their cause, the largest
chunk difference and both latencies (see vita_bench/evaluation/parity.py). The ONNX graph is cached
beside the checkpoint (its folder must be writable). Writes no results row.
"""

from __future__ import annotations

import argparse
import sys

from vita_bench.errors import PluginError, UsageError


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--checkpoint", required=True)
    p.add_argument("--runtime", required=True, help="compile or onnx")
    p.add_argument("--precision", default="fp32")
    p.add_argument("--episodes", type=int, default=200)
    p.add_argument("--eval-seed", type=int, default=100_000)
    p.add_argument("--envs", type=int, default=25)
    args = p.parse_args(argv)
    from vita_bench.evaluation.parity import success_parity
    from vita_bench.threads import work_threads

    try:
        import torch

        torch.set_num_threads(work_threads())
        report, _, _ = success_parity(args.checkpoint, args.runtime, args.precision, args.episodes, args.eval_seed,
                                      args.envs)
    except (UsageError, PluginError) as exc:
        print(f"runtime_parity: {exc}", file=sys.stderr)
        return 2
    print(report.text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
