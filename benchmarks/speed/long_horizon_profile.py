"""cProfile of one PS-GAIL iteration at the paper's scale (100 slots x 200 steps, 100 agents, 10 discriminator epochs).

The setting of ``long_horizon_iteration.py`` (the synthetic long road, one instance of 100 controlled vehicles, episodes
of 200 steps, the discriminator at 10 epochs of batch 1 000), one torch thread. One iteration runs unprofiled first
(lazy initialisation, the numba kernels' load), then one under ``cProfile`` with a CPU-time clock (the machine is
shared: wall time would count other processes). The profiler's own cost falls on Python-heavy code (many small calls),
so the shares of the rollout and the optimizers' Python are inflated against the matrix products.

Written: the ``.prof`` dump, and a JSON of the split into the iteration's parts (rollout and its env step, reward
scoring and policy forward; discriminator training; the TRPO step and its Fisher-vector products; value fit; GAE)
with the top functions by own time.

Run (from the repository root)::

    python benchmarks/speed/long_horizon_profile.py --out benchmarks/results/long_horizon_profile/profile.json

``--stats FILE.prof`` only re-reads an earlier dump into the JSON.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import cProfile  # noqa: E402
import json  # noqa: E402
import pstats  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "benchmarks" / "realism"))
sys.path.insert(0, str(ROOT / "benchmarks"))

#: part of the iteration -> (file suffix, function name) of the call whose cumulative time it is
PARTS: dict[str, tuple[str, str]] = {
    "iteration (learn)": ("trpo_recurrent/trpo_recurrent.py", "learn"),
    "rollout (collect_rollouts)": ("trpo_recurrent/trpo_recurrent.py", "collect_rollouts"),
    "  env step (DrivingVecEnv.step_wait)": ("envs/vec_env.py", "step_wait"),
    "  reward: discriminator scores (VecDiscriminatorReward._score)": ("adversarial/reward_wrapper.py", "_score"),
    "  reward: normalisation": ("adversarial/reward_wrapper.py", "normalize_score"),
    "  policy forward (contrib RecurrentActorCriticPolicy.forward)": ("sb3_contrib/common/recurrent/policies.py", "forward"),
    "  rollout buffer add": ("sb3_contrib/common/recurrent/buffers.py", "add"),
    "  truncation bootstrap": ("trpo_recurrent/trpo_recurrent.py", "_bootstrap_truncated"),
    "  GAE (compute_returns_and_advantage)": ("stable_baselines3/common/buffers.py", "compute_returns_and_advantage"),
    "discriminator training (DiscriminatorTrainer.train)": ("adversarial/discriminator/trainer.py", "train"),
    "  dropout keep masks": ("adversarial/discriminator/fused_gradients.py", "_dropout_keep_masks"),
    "TRPO step (_trust_region_step)": ("trpo_recurrent/trpo_recurrent.py", "_trust_region_step"),
    "  conjugate gradient (sb3_contrib)": ("sb3_contrib/common/utils.py", "conjugate_gradient_solver"),
    "  Fisher-vector products": ("trpo_recurrent/trpo_recurrent.py", "fisher_vector_product"),
    "value fit (_fit_value_function)": ("trpo_recurrent/trpo_recurrent.py", "_fit_value_function"),
    "sequence batch (RecurrentSequenceRolloutBuffer.get)": ("common/recurrent/buffers.py", "get"),
    "diagnostics (_record_diagnostics)": ("adversarial/trainer.py", "_record_diagnostics"),
}


def profile(dump: Path) -> dict[str, Any]:
    """Build the model, run one iteration, profile the next; write the dump and return the timings."""
    import long_horizon_common as lh
    import torch as th
    from stable_baselines3.common.logger import configure

    from sb3_psgail.adversarial import PSGAIL
    from sb3_psgail.envs import DrivingVecEnv
    from sb3_psgail.sim.simulator import Simulator

    th.set_num_threads(1)
    ts = lh.training_set({"synthetic": 1.0})
    sim = Simulator(ts.scenes)
    env = DrivingVecEnv(ts.scenes, n_slots=100, agents_per_scene=100, horizon=200, prime_steps=lh.PRIME, seed=0, simulator=sim)
    demos, _ = lh.demonstrations(ts, sim)
    model = PSGAIL(
        "MlpGruPolicy", env, demos, n_steps=200, gamma=0.99, batch_size=1000, seed=0, device="cpu",
        **{lh.trainer_kwargs_name(): {"n_epochs": 10, "batch_size": 1000}},
    )  # fmt: skip
    model.set_logger(configure(None, []))
    c0 = time.process_time()
    model.learn(20_000)  # unprofiled: lazy initialisation
    first_cpu = time.process_time() - c0
    prof = cProfile.Profile(time.process_time)
    c0, w0, load0 = time.process_time(), time.perf_counter(), os.getloadavg()
    prof.enable()
    model.learn(20_000, reset_num_timesteps=False)
    prof.disable()
    timing = {
        "first_iteration_cpu_s_unprofiled": first_cpu,
        "profiled_iteration_cpu_s": time.process_time() - c0,
        "profiled_iteration_wall_s": time.perf_counter() - w0,
        "load_average_before": load0,
        "load_average_after": os.getloadavg(),
    }
    prof.dump_stats(str(dump))
    return timing


def split(dump: Path) -> dict[str, Any]:
    """Cumulative CPU seconds of each part, and the 25 functions with the most own time."""
    stats = pstats.Stats(str(dump)).stats  # type: ignore[attr-defined]
    parts: dict[str, float] = {}
    for part, (suffix, name) in PARTS.items():
        hits = [v[3] for (f, _, fn), v in stats.items() if f.endswith(suffix) and fn == name]
        parts[part] = max(hits) if hits else 0.0
    top = sorted(stats.items(), key=lambda kv: -kv[1][2])[:25]
    return {
        "parts_cpu_s": parts,
        "top_own_time": [
            {"function": f"{f.split('site-packages/')[-1]}:{line}({fn})", "calls": v[1], "own_s": v[2], "cumulative_s": v[3]}
            for (f, line, fn), v in top
        ],
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", type=Path, default=ROOT / "benchmarks/results/long_horizon_profile/profile.json")
    parser.add_argument("--stats", type=Path, help="an earlier .prof dump to read instead of profiling")
    args = parser.parse_args()
    from provenance import machine_info

    dump = args.stats or args.out.with_suffix(".prof")
    timing = {} if args.stats else profile(dump)
    result = {"command": " ".join(["python", "benchmarks/speed/long_horizon_profile.py", *sys.argv[1:]]), **timing}
    result.update(split(dump))
    result["machine"] = machine_info()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(result, indent=2) + "\n")
    for part, seconds in result["parts_cpu_s"].items():
        print(f"{seconds:8.3f}  {part}")


if __name__ == "__main__":
    main()
