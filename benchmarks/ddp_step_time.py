"""Training step time of state-PushT VITA in 1 and in N data-parallel processes (gloo on the CPU).

Each configuration trains a fresh run through ``vita-bench train --nproc P`` and reads the step
rate rank 0 logged over the run's steps (``train_log.csv``; process start-up, imports and the
process-group rendezvous are not in it). Every process gets the thread rule's count (one each on
a 2-core machine), so the comparison is of processes, not of threads.

    python benchmarks/ddp_step_time.py [--steps 40] [--nproc 2] [--episodes 10]
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import pandas as pd

TINY = ["--preset", "cpu", "--set", "latent_dim=32", "--set", "flow_layers=1", "--set", "decoder_blocks=1",
        "--set", "state_hidden_dim=32", "--batch-size", "8"]
CONFIGS = {"tiny (batch 8)": TINY, "cpu preset (batch 128)": ["--preset", "cpu", "--batch-size", "128"]}


def vita_bench(*args: str) -> None:
    subprocess.run([sys.executable, "-m", "vita_bench", *args], check=True, stdout=subprocess.DEVNULL)


def step_ms(store: Path, flags: list[str], nproc: int, steps: int, run_dir: Path) -> float:
    vita_bench("train", "--policy", "vita", "--task", "PushT", "--obs", "state", "--demos-path", str(store), *flags,
               "--steps", str(steps), "--eval-every", "0", "--device", "cpu", "--quiet", "--nproc", str(nproc),
               "--run-dir", str(run_dir))
    return 1000.0 / float(pd.read_csv(run_dir / "train_log.csv").steps_per_s.iloc[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=40)
    parser.add_argument("--nproc", type=int, default=2)
    parser.add_argument("--episodes", type=int, default=10, help="scripted state demos to train on")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        store = Path(tmp) / "demos.zarr"
        vita_bench("demos", "--task", "PushT", "--episodes", str(args.episodes), "--no-images", "--quiet",
                   "--out", str(store))
        print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.1f} at the start; "
              f"{args.steps} steps per figure")
        for name, flags in CONFIGS.items():
            times = {n: step_ms(store, flags, n, args.steps, Path(tmp) / f"{name[:4]}-{n}") for n in (1, args.nproc)}
            print(f"{name}: " + ", ".join(f"{n} process{'es' if n > 1 else ''} {ms:.1f} ms/step"
                                          for n, ms in times.items()))
        print(f"load average {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
