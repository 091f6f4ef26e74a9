"""Discriminator and TRPO settings compared by validation realism at an equal training-time budget (real US-101 split).

Each run trains PS-GAIL (library defaults but for the arm's discriminator trainer or TRPO settings) on the 16 training scenes
for ``--budget`` seconds of this process's CPU time spent training (rollouts, discriminator, TRPO; evaluation
excluded), and every ``--eval-every`` seconds of it evaluates the deterministic policy on the 5 validation scenes,
every vehicle controlled (``--eval-rollouts`` rollouts of ``--horizon`` steps, seed 1: the same instances for every
arm, seed and point, and for the constant-velocity baseline). CPU time is the budget because the machine is shared:
wall-clock is recorded beside it. The curve gives the time to a driver that beats constant velocity at 4 s (first
evaluation with a lower position RMSE at 4 s), or says it was not reached in the budget.

Training: 100 slots x 40 steps per iteration (4 000 pairs), horizon 40 (the scenes last 5-17 s), the curriculum
10 -> 30 agents per scene in steps of 10 every ``--curriculum-every`` iterations, value-fit minibatch 1 000 unless the
arm sets ``batch_size``, one torch thread.

Each run writes ``runs/<arm>_seed<k>.json`` under ``--out`` (skipped when it exists); ``table.json`` / ``table.md``
aggregate what exists. Run::

    nice -n 5 python benchmarks/realism/iteration_defaults.py --arms default,e10_bf16 --seeds 0,1,2 --budget 200
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "benchmarks"))
from provenance import result_provenance  # noqa: E402

#: discriminator trainer settings of each arm (on top of the library defaults)
ARMS: dict[str, dict[str, Any]] = {
    "default": {},
    "e10": {"n_epochs": 10},
    "e10_bf16": {"n_epochs": 10, "compute_dtype": "bfloat16", "dropout_rng": "pcg64"},
    "e5_bf16": {"n_epochs": 5, "compute_dtype": "bfloat16", "dropout_rng": "pcg64"},
    "e10_nb2_bf16": {"n_epochs": 10, "n_batches_per_epoch": 2, "compute_dtype": "bfloat16", "dropout_rng": "pcg64"},
    # the TRPO side, with the library's discriminator defaults: the value fit's minibatch (SB3-contrib's 128, the
    # command line's 1 000) and the Fisher products on every k-th sequence
    "vb128": {"batch_size": 128},
    "vb1000": {"batch_size": 1000},
    "vb1000_fisher4": {"batch_size": 1000, "fisher_sub_sampling_factor": 4},
    "e5_vb1000_fisher4": {"n_epochs": 5, "batch_size": 1000, "fisher_sub_sampling_factor": 4},
}
#: arm keys that are the model's (RecurrentTRPO) arguments; the others are the discriminator trainer's
MODEL_KEYS = ("batch_size", "fisher_sub_sampling_factor")


def evaluate_rmse(args: argparse.Namespace, method: Any, sim: Any) -> dict[str, float]:
    from ablation_realism import evaluation_row

    from sb3_psgail.evaluation import evaluate

    df = evaluate(method, None, simulator=sim, n_controlled="all", n_rollouts=args.eval_rollouts, horizon=args.horizon, seed=1)
    return evaluation_row(df)


def run_one(args: argparse.Namespace, arm: str, seed: int, data: Any) -> dict[str, Any]:
    import torch as th

    from sb3_psgail.adversarial import PSGAIL
    from sb3_psgail.envs import DrivingVecEnv
    from sb3_psgail.experts.demonstrations import extract_demonstrations

    th.set_num_threads(1)
    train, _, sim, val_sim = data
    env = DrivingVecEnv(train, n_slots=args.n_slots, agents_per_scene=10, horizon=args.horizon, seed=seed, simulator=sim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demos = extract_demonstrations(train, simulator=env.sim)
    top = min(30, env.max_agents_per_scene)
    curriculum = {"start": min(10, top), "increment": 10, "every_n_iterations": args.curriculum_every, "max_agents": top}
    model = PSGAIL(
        "MlpGruPolicy",
        env,
        demos,
        curriculum=curriculum,
        n_steps=args.n_steps,
        seed=seed,
        device="cpu",
        discriminator_trainer_kwargs={k: v for k, v in ARMS[arm].items() if k not in MODEL_KEYS},
        **{"batch_size": 1000, **{k: v for k, v in ARMS[arm].items() if k in MODEL_KEYS}},
    )
    batch = args.n_slots * args.n_steps
    train_cpu = train_wall = 0.0
    next_eval = args.eval_every
    curve: list[dict[str, Any]] = []
    eval_cpu = 0.0
    while train_cpu < args.budget:
        w, c = time.perf_counter(), time.process_time()
        model.learn(batch, reset_num_timesteps=False)
        train_cpu += time.process_time() - c
        train_wall += time.perf_counter() - w
        if train_cpu >= next_eval or train_cpu >= args.budget:
            c = time.process_time()
            row = evaluate_rmse(args, model, val_sim)
            eval_cpu += time.process_time() - c
            curve.append({"train_cpu_s": train_cpu, "train_wall_s": train_wall, "iterations": int(model.n_iterations), **row})
            print(
                f"{arm} seed {seed}: {train_cpu:.0f} s CPU, it {model.n_iterations}, RMSE@4s {row['rmse_pos_4s']:.2f}",
                flush=True,
            )
            next_eval += args.eval_every
    return {
        "arm": arm,
        "seed": seed,
        "settings": {k: str(v) for k, v in ARMS[arm].items()},
        "train_cpu_s": train_cpu,
        "train_wall_s": train_wall,
        "eval_cpu_s": eval_cpu,
        "n_iterations": int(model.n_iterations),
        "final": curve[-1],
        "curve": curve,
    }


def summarise(out: Path, baseline: dict[str, float]) -> dict[str, Any]:
    """Mean and std over seeds of the final evaluation, and the time to beat constant velocity at 4 s."""
    records = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    cv = baseline["rmse_pos_4s"]
    table: dict[str, Any] = {}
    keys = ("rmse_pos_1s", "rmse_pos_4s", "rmse_speed_4s", "collision_rate", "offroad_rate", "hard_brake_rate",
            "hard_accel_frac")  # fmt: skip
    for rec in records:
        entry = table.setdefault(rec["arm"], {"seeds": [], "final": {k: [] for k in keys}, "n_iterations": [],
                                              "time_to_beat_cv": []})  # fmt: skip
        entry["seeds"].append(rec["seed"])
        entry["n_iterations"].append(rec["n_iterations"])
        for k in keys:
            entry["final"][k].append(rec["final"][k])
        hit = next((p for p in rec["curve"] if p["rmse_pos_4s"] < cv), None)
        entry["time_to_beat_cv"].append(
            None
            if hit is None
            else {"train_cpu_s": hit["train_cpu_s"], "train_wall_s": hit["train_wall_s"], "iterations": hit["iterations"]}
        )
    for entry in table.values():
        entry["mean_std"] = {
            k: [float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else 0.0] for k, v in entry["final"].items()
        }
    lines = ["| arm | seeds | iterations | " + " | ".join(keys) + " | time to beat CV @4 s (train CPU s) |",
             "|" + "---|" * (len(keys) + 4)]  # fmt: skip
    for arm, entry in table.items():
        cells = [f"{m:.3f} ± {s:.3f}" for m, s in entry["mean_std"].values()]
        hits = ", ".join("not reached" if h is None else f"{h['train_cpu_s']:.0f}" for h in entry["time_to_beat_cv"])
        its = ", ".join(str(n) for n in entry["n_iterations"])
        lines.append(f"| {arm} | {','.join(map(str, entry['seeds']))} | {its} | " + " | ".join(cells) + f" | {hits} |")
    lines.append("| *constant velocity* | – | – | " + " | ".join(f"{baseline[k]:.3f}" for k in keys) + " | – |")
    (out / "table.md").write_text("\n".join(lines) + "\n")
    return table


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--arms", default="default,e10_bf16")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--budget", type=float, default=200.0, help="training CPU seconds per run")
    p.add_argument("--eval-every", type=float, default=40.0, help="training CPU seconds between evaluations")
    p.add_argument("--eval-rollouts", type=int, default=30)
    p.add_argument("--n-slots", type=int, default=100)
    p.add_argument("--n-steps", type=int, default=40)
    p.add_argument("--horizon", type=int, default=40)
    p.add_argument("--curriculum-every", type=int, default=15)
    p.add_argument("--out", type=Path, default=REPO / "benchmarks" / "results" / "iteration_defaults" / "ablation")
    p.add_argument("--table-only", action="store_true")
    args = p.parse_args()
    arms = args.arms.split(",")
    for arm in arms:
        if arm not in ARMS:
            raise SystemExit(f"unknown arm {arm!r}; known: {sorted(ARMS)}")
    out: Path = args.out
    (out / "runs").mkdir(parents=True, exist_ok=True)
    with (out / "commands.txt").open("a") as fh:
        fh.write(shlex.join(["python", "benchmarks/realism/iteration_defaults.py", *sys.argv[1:]]) + "\n")
    base_path = out / "baseline_constant_velocity.json"
    data: Any = None
    if not args.table_only or not base_path.exists():
        from ablation_realism import load_data

        from sb3_psgail.sim.simulator import Simulator

        train, val = load_data("real")
        data = (train, val, Simulator(train), Simulator(val))
    if not base_path.exists():
        from sb3_psgail.evaluation import BASELINES

        base_path.write_text(json.dumps(evaluate_rmse(args, BASELINES["constant_velocity"](), data[3]), indent=2))
    baseline = json.loads(base_path.read_text())
    if not args.table_only:
        for seed in (int(s) for s in args.seeds.split(",")):
            for arm in arms:
                path = out / "runs" / f"{arm}_seed{seed}.json"
                lock = path.with_suffix(".running")
                if path.exists():
                    continue
                try:  # a second process of the same ablation takes the next run (the claim is atomic)
                    os.close(os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
                except FileExistsError:
                    continue
                rec = run_one(args, arm, seed, data)
                rec["config"] = {k: str(v) for k, v in vars(args).items()}
                rec["provenance"] = result_provenance()
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps(rec, indent=2))
                tmp.replace(path)
                lock.unlink()
    summarise(out, baseline)
    print((out / "table.md").read_text())


if __name__ == "__main__":
    main()
