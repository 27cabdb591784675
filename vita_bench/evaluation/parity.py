"""Success parity of a runtime: the same episodes under eager fp32 and under the runtime, compared.

Both evaluations run the same seeds with the same per-episode noise streams, so an episode whose
outcome differs differs because the runtime's chunks differ from eager's by rounding and the
closed loop (the simulator, then the next observation) carried that difference on. The report
states the per-episode agreement, each differing episode, and the largest chunk difference on
real observations at the checkpoint's policy boundary: its task's expert episodes on seeds
:data:`CHUNK_SEED` on, apart from the int8 calibration seeds (the numeric side of the same question).
``scripts/runtime_parity.py`` is its command line.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import torch

from vita_bench.evaluation.evaluate import EvalResult, evaluate_checkpoint
from vita_bench.policies import noise
from vita_bench.policies.runtimes import ExportCache, apply_inference
from vita_bench.policies.runtimes.calibration import expert_observations
from vita_bench.runspec import EvalProtocol
from vita_bench.training.checkpoint import Checkpoint


@dataclass
class ParityReport:
    runtime: str
    precision: str
    seeds: list[int]
    eager: list[bool]
    other: list[bool]
    max_chunk_diff: float
    max_chunk: float
    eager_latency_ms: float
    other_latency_ms: float

    @property
    def differing(self) -> list[int]:
        return [s for s, a, b in zip(self.seeds, self.eager, self.other) if a != b]

    def text(self) -> str:
        n, diff = len(self.seeds), self.differing
        lines = [f"eager fp32: {sum(self.eager)}/{n} successes; {self.runtime} {self.precision}: {sum(self.other)}/{n}",
                 f"per-episode outcomes agree on {n - len(diff)}/{n} episodes",
                 f"one chunk, largest |{self.runtime} - eager| {self.max_chunk_diff:.2e} (chunk magnitude "
                 f"{self.max_chunk:.2f})",
                 f"latency per chunk (batch 1): eager {self.eager_latency_ms:.2f} ms, {self.runtime} "
                 f"{self.other_latency_ms:.2f} ms"]
        if diff:
            by = "rounding only" if self.precision == "fp32" else f"{self.precision} rounding"
            lines.append(f"differing episodes (seeds): {' '.join(map(str, diff))}; cause: the chunks differ by "
                         f"{by} (above), which the closed loop carried into another trajectory")
        return "\n".join(lines)


CHUNK_SEED = 400_000


@torch.no_grad()
def chunk_difference(checkpoint: Path, runtime: str, precision: str, cache: ExportCache, rows: int = 8
                     ) -> tuple[float, float]:
    """Largest |runtime chunk - eager fp32 chunk| and the largest |eager| entry over ``rows`` expert observations."""
    ckpt = Checkpoint.load(checkpoint)
    eager = ckpt.build_runner().eval()
    other = apply_inference(ckpt.build_runner(), precision, runtime, cache)
    worst = scale = 0.0
    for seed, obs in enumerate(expert_observations(eager, rows, CHUNK_SEED)):
        gens = [noise.episode_generator(seed)]
        with noise.row_streams(gens):
            a = eager.policy.predict_chunk(obs)
        with noise.row_streams([noise.episode_generator(seed)]):
            b = (other.engine or other.policy).predict_chunk(other.to_policy_dtype(obs))
        worst = max(worst, float((a - b.float()).abs().max()))
        scale = max(scale, float(a.abs().max()))
    return worst, scale


def success_parity(checkpoint: str | Path, runtime: str, precision: str = "fp32", episodes: int = 200,
                   eval_seed: int = 100_000, num_envs: int = 25, device: torch.device = torch.device("cpu"),
                   progress: bool = True) -> tuple[ParityReport, EvalResult, EvalResult]:
    """Evaluate ``checkpoint`` under eager fp32 and under ``runtime``/``precision`` on the same episodes."""
    checkpoint = Path(checkpoint)
    results = []
    for rt, prec in (("eager", "fp32"), (runtime, precision)):
        protocol = EvalProtocol(episodes=episodes, eval_seed=eval_seed, checkpoint="file", precision=prec, runtime=rt)
        results.append(evaluate_checkpoint(checkpoint, protocol, num_envs=num_envs, vectorization="sync",
                                           device=device, progress=progress))
    eager, other = results
    cache = ExportCache.beside(checkpoint, other.row.checkpoint_sha256)
    worst, scale = chunk_difference(checkpoint, runtime, precision, cache)
    report = ParityReport(runtime, precision, [e.seed for e in eager.episodes], [e.success for e in eager.episodes],
                          [e.success for e in other.episodes], worst, scale, eager.row.latency_ms_median,
                          other.row.latency_ms_median)
    return report, eager, other
