"""Write tests/data/policy_reference.npz: the built-in policies' outputs the contract test compares.

Run after a deliberate numerical change (new initialization, another solver), from the repository
root, and commit the file with the change that explains it:

    OMP_NUM_THREADS=1 PYTHONPATH=. python tests/helpers/make_policy_references.py
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).parents[1]))  # tests/, where the helpers package is

from helpers.policy_contract import OBS_MODES, REFERENCES, reference_outputs  # noqa: E402
from vita_bench.policies.registry import discover  # noqa: E402


def main() -> None:
    torch.set_num_threads(1)
    builtins = [n for n, e in discover().items() if e.error is None and e.builtin]
    outputs = {}
    for name in builtins:
        for obs_mode in OBS_MODES:
            outputs.update(reference_outputs(name, obs_mode))
    REFERENCES.parent.mkdir(exist_ok=True)
    np.savez(REFERENCES, **outputs, torch_version=np.array(torch.__version__))
    print(f"wrote {len(outputs)} arrays for {', '.join(builtins)} to {REFERENCES}")


if __name__ == "__main__":
    main()
