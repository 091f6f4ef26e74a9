"""The exact speed-ups of one PS-GAIL iteration, each timed side by side with the code path it replaced, in one process.

At the paper's batch (10 000 pairs, 10 scenes x 10 agents, one torch thread), after one warm-up iteration:

- ``trpo``: ``RecurrentTRPO.train`` (trust-region step + value fit) on the same rollout with the GRU step loop
  (``common/recurrent/gru.py``) and with ``nn.GRU`` (``USE_STEP_LOOP = False``), alternating; the policy, its
  optimizer and torch's global generator are restored before each call, so every call does the same work, and
  the parameters it reaches are compared bit for bit between the two paths.
- ``discriminator``: one ``DiscriminatorTrainer.train`` call (40 epochs, 400 updates) on the same discriminator, data and
seed through
  today's loop and through the loop it replaced (copied below: ``normalize_inputs(cat(...))``, ``clip_grad_norm_``,
  per-tensor Adam), alternating, each from the same starting state; the discriminators reached are compared bit for bit.

Run: ``python benchmarks/speed/iteration_parts.py [--rounds 3] [--out benchmarks/results/iteration_parts/...]``
"""

from __future__ import annotations

import argparse
import copy
import json
import math
import os
import statistics
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

import sb3_psgail

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info
from sb3_psgail.adversarial import PSGAIL
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, fused_gradients
from sb3_psgail.common.recurrent import gru as gru_module
from sb3_psgail.data.synthetic import SyntheticConfig, synthetic_scenes
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.trpo_recurrent import RecurrentTRPO


def previous_critic_train(trainer: DiscriminatorTrainer, gen_obs: np.ndarray, gen_acts: np.ndarray) -> None:
    """``DiscriminatorTrainer.train`` before this change, for the default ReLU discriminator (torch dropout, no logging)."""
    assert trainer.action_space is not None
    trainer.replay.add(gen_obs, np.clip(gen_acts, trainer.action_space.low, trainer.action_space.high))
    union_obs, union_acts = trainer.replay.arrays()
    gen_inputs = th.as_tensor(np.concatenate([union_obs, union_acts], axis=1), dtype=trainer._dtype)
    half = trainer.batch_size // 2
    n_updates = trainer.n_epochs * math.ceil(len(gen_obs) / half)
    gen_idx = th.randint(0, len(gen_inputs), (n_updates, half), generator=trainer.generator)
    expert_idx = trainer._expert_indices(n_updates * half).view(n_updates, half)
    alphas = th.rand(n_updates, half, 1, generator=trainer.generator, dtype=trainer._dtype)
    dropout_seed = int(th.randint(0, 2**62, (1,), generator=trainer.generator).item())
    layers = fused_gradients._relu_mlp_layers(trainer.discriminator)
    assert layers is not None
    hidden, output = layers
    params = [p for linear, _ in hidden for p in (linear.weight, linear.bias)] + [output.weight, output.bias]
    stats = []
    trainer.discriminator.train()
    with th.random.fork_rng(devices=[]):
        th.random.default_generator.manual_seed(dropout_seed)
        for update in range(n_updates):
            x_expert = th.index_select(trainer._expert_inputs, 0, expert_idx[update])
            x_gen = th.index_select(gen_inputs, 0, gen_idx[update])
            trainer.optimizer.zero_grad(set_to_none=True)
            with th.no_grad():
                z = trainer.discriminator.normalize_inputs(th.cat([x_expert, x_gen]))
                grads, scores, penalty = fused_gradients._relu_mlp_update_grads(
                    hidden, output, z, alphas[update], trainer.gp_weight, training=True, workspace=trainer._workspace
                )
                for param, grad in zip(params, grads, strict=True):
                    param.grad = grad
                loss = scores[half:].mean() - scores[:half].mean() + trainer.gp_weight * penalty
            max_norm = trainer.max_grad_norm if trainer.max_grad_norm is not None else math.inf
            grad_norm = th.nn.utils.clip_grad_norm_(trainer.discriminator.parameters(), max_norm)
            trainer.optimizer.step()
            stats.append([loss, penalty, grad_norm])
    trainer.discriminator.eval()


def timed(fn: Any) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - wall, time.process_time() - cpu


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--rounds", type=int, default=3, help="alternating (new, previous) pairs per part")
    parser.add_argument("--out", default="benchmarks/results/iteration_parts/iteration_parts.json")
    args = parser.parse_args()
    th.set_num_threads(1)
    machine = machine_info(torch=th.__version__)
    scenes = synthetic_scenes(SyntheticConfig.large())
    env = DrivingVecEnv(scenes, n_slots=100, agents_per_scene=10, horizon=200, seed=0)
    demos = extract_demonstrations(scenes, simulator=env.sim)
    model = PSGAIL("MlpGruPolicy", env, demos, n_steps=100, batch_size=1000, seed=0)
    model.learn(10_000)  # warm-up iteration: a real rollout in the buffer, a trained discriminator

    # --- trust-region step + value fit ---------------------------------------------------------------------------
    policy_state = copy.deepcopy(model.policy.state_dict())
    optimizer_state = copy.deepcopy(model.policy.optimizer.state_dict())
    rng_state = th.get_rng_state()
    trpo: dict[str, dict[str, list[float]]] = {"step_loop": {"wall_s": [], "cpu_s": []}, "nn_gru": {"wall_s": [], "cpu_s": []}}
    reached: dict[str, list[th.Tensor]] = {}
    for _ in range(args.rounds):
        for path in trpo:
            gru_module.USE_STEP_LOOP = path == "step_loop"
            model.policy.load_state_dict(policy_state)
            model.policy.optimizer.load_state_dict(copy.deepcopy(optimizer_state))  # Adam steps its state in place
            th.set_rng_state(rng_state)  # the conjugate-gradient start and the value-fit minibatches
            wall, cpu = timed(lambda: RecurrentTRPO.train(model))
            trpo[path]["wall_s"].append(wall)
            trpo[path]["cpu_s"].append(cpu)
            reached[path] = [p.detach().clone() for p in model.policy.parameters()]
    gru_module.USE_STEP_LOOP = True
    trpo_equal = all(th.equal(a, b) for a, b in zip(reached["step_loop"], reached["nn_gru"], strict=True))

    # --- discriminator: 40 epochs on the rollout ------------------------------------------------------------------------
    assert model.discriminator_trainer is not None and model._expert is not None
    gen_obs = model.rollout_buffer.observations.reshape(-1, model.observation_space.shape[0])  # type: ignore[index]
    gen_acts = model.rollout_buffer.actions.reshape(-1, model.action_space.shape[0])  # type: ignore[index]
    critic_state = copy.deepcopy(model.discriminator.state_dict())

    def fresh(foreach: bool) -> DiscriminatorTrainer:
        discriminator = copy.deepcopy(model.discriminator)
        discriminator.load_state_dict(critic_state)
        return DiscriminatorTrainer(
            discriminator, *model._expert, action_space=model.action_space, device="cpu", seed=0,  # type: ignore[arg-type]
            optimizer_kwargs={"foreach": foreach},
        )  # fmt: skip

    discriminator: dict[str, dict[str, list[float]]] = {
        "today": {"wall_s": [], "cpu_s": []},
        "previous": {"wall_s": [], "cpu_s": []},
    }
    discriminators: dict[str, DiscriminatorTrainer] = {}
    for _ in range(args.rounds):
        for path in discriminator:
            discriminators[path] = trainer = fresh(foreach=path == "today")
            run = (
                (lambda t=trainer: t.train(gen_obs, gen_acts))
                if path == "today"
                else (lambda t=trainer: previous_critic_train(t, gen_obs, gen_acts))
            )
            wall, cpu = timed(run)
            discriminator[path]["wall_s"].append(wall)
            discriminator[path]["cpu_s"].append(cpu)
    critic_equal = all(
        th.equal(a, b)
        for a, b in zip(
            discriminators["today"].discriminator.parameters(),
            discriminators["previous"].discriminator.parameters(),
            strict=True,
        )
    )

    def summary(record: dict[str, dict[str, list[float]]], new: str, old: str) -> dict[str, Any]:
        out: dict[str, Any] = {
            path: {**values, **{f"{k}_median": statistics.median(v) for k, v in values.items()}}
            for path, values in record.items()
        }
        out["new_over_previous_cpu_median"] = out[new]["cpu_s_median"] / out[old]["cpu_s_median"]
        return out

    result = {
        "command": " ".join([sys.executable.split("/")[-1], *sys.argv]),
        "commit": git("rev-parse", "HEAD"),
        "sb3_psgail": str(Path(sb3_psgail.__file__).parent),
        "machine": {**machine, "load_average_at_end": os.getloadavg()},
        "torch_threads": 1,
        "batch_pairs": 10_000,
        "trpo_train": {**summary(trpo, "step_loop", "nn_gru"), "parameters_bitwise_equal": trpo_equal},
        "critic_train_400_updates": {**summary(discriminator, "today", "previous"), "parameters_bitwise_equal": critic_equal},
    }
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps({k: v for k, v in result.items() if k in ("trpo_train", "critic_train_400_updates")}, indent=2))


if __name__ == "__main__":
    main()
