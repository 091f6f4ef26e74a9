"""Is training bit-identical across torch thread counts and kernel paths on one host? Two PS-GAIL iterations per
configuration, each in its own process, compared by a digest of every parameter and by the largest difference.

    python benchmarks/realism/thread_determinism.py --out benchmarks/results/thread_determinism/result.json

Each configuration runs twice (same settings) to tell run-to-run noise from a thread or kernel effect.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import shlex
import subprocess
import sys
from pathlib import Path
from typing import Any

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))  # benchmarks/, for provenance

#: (torch threads, SB3_PSGAIL_KERNELS) of each configuration; the first is the reference
CONFIGS = [(1, "auto"), (1, "auto"), (2, "auto"), (2, "auto"), (1, "numpy")]


def train(threads: int, out: Path) -> None:
    """One run in this process: two iterations of PS-GAIL, parameters saved to ``out``."""
    import numpy as np
    import torch as th

    th.set_num_threads(threads)
    from sb3_psgail.adversarial import PSGAIL
    from sb3_psgail.envs import DrivingVecEnv
    from sb3_psgail.evaluation.provenance import provenance
    from sb3_psgail.experts.demonstrations import extract_demonstrations
    from sb3_psgail.testing.scenes import make_straight_road_scene

    scene = make_straight_road_scene(60, 200, rng=np.random.default_rng(0), num_lanes=4)
    demos = extract_demonstrations([scene])
    env = DrivingVecEnv([scene], n_slots=40, agents_per_scene=10, horizon=100, seed=5)
    model = PSGAIL("MlpGruPolicy", env, demos, n_steps=50, batch_size=400, seed=3,
                   discriminator_trainer_kwargs={"n_epochs": 4, "batch_size": 2000})  # fmt: skip
    model.learn(2 * 50 * 40)
    params = {f"policy.{k}": v for k, v in model.policy.state_dict().items()}
    params.update({f"discriminator.{k}": v for k, v in model.discriminator.state_dict().items()})
    th.save({k: v.clone() for k, v in params.items()}, out)
    out.with_suffix(".json").write_text(json.dumps(provenance()))


def digest(params: dict[str, Any]) -> str:
    h = hashlib.sha256()
    for key in sorted(params):
        h.update(key.encode())
        h.update(params[key].numpy().tobytes())
    return h.hexdigest()[:16]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path("benchmarks/results/thread_determinism/result.json"))
    parser.add_argument("--_worker", nargs=2, metavar=("THREADS", "FILE"), help=argparse.SUPPRESS)
    opts = parser.parse_args()
    if opts._worker:
        train(int(opts._worker[0]), Path(opts._worker[1]))
        return
    import torch as th
    from provenance import result_provenance

    opts.out.parent.mkdir(parents=True, exist_ok=True)
    runs = []
    reference = None
    for i, (threads, kernels) in enumerate(CONFIGS):
        file = opts.out.parent / f"run{i}.pt"
        env = {**os.environ, "SB3_PSGAIL_KERNELS": kernels, "OMP_NUM_THREADS": str(threads)}
        subprocess.run([sys.executable, __file__, "--_worker", str(threads), str(file)], check=True, env=env)
        params = th.load(file)
        worker = json.loads(file.with_suffix(".json").read_text())
        if reference is None:
            reference = params
        diff = max(float((params[k] - reference[k]).abs().max()) for k in params)
        runs.append({"torch_threads": worker["torch_threads"], "kernels": worker["kernels"], "digest": digest(params),
                     "max_abs_diff_vs_first": diff})  # fmt: skip
        print(json.dumps(runs[-1]), flush=True)
        file.unlink()
        file.with_suffix(".json").unlink()
        # written after every run, so that a run stopped part-way keeps what it measured
        report = {"command": shlex.join(["python", *sys.argv]), "provenance": result_provenance(), "runs": runs,
                  "complete": len(runs) == len(CONFIGS)}  # fmt: skip
        opts.out.write_text(json.dumps(report, indent=2) + "\n")
    print(f"wrote {opts.out}")


if __name__ == "__main__":
    main()
