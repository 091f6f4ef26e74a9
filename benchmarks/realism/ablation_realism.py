"""Ablation of the realism options (issue 9): which change ends the bang-bang driving, and which drives like people?

Every cell trains PS-GAIL on the same budget and seeds and evaluates the deterministic policy on the same validation
instances, every vehicle controlled. A variant is a ``+``-joined list of components:

==================  ===================================================================================================
``default``         the defaults before issue 9 (clipped Gaussian, the discriminator scores the clipped action, expert
                    statistics); every variant starts from these, spelled out (``BASE``)
``sampled``         the discriminator scores and trains on the raw Gaussian sample (``discriminator_action="sampled"``)
``squash``          a tanh-squashed Gaussian policy (``policy_kwargs={"squash_actions": True}``)
``zscore``          z-scored actions in the discriminator's input (``discriminator_normalize_actions=True``)
``selfnorm``        the policy's observations self-normalised for the discriminator
(``discriminator_obs_normalization="policy"``)
``original``        ``preset="original"`` (the discriminator's epochs and batch are kept at the cell's budget)
``bc``              behaviour-cloning warm start (``bc_epochs``)
``bconly``          behaviour cloning alone: no adversarial iteration (the BC method)
``rail``            reward augmentation (:class:`~sb3_psgail.adversarial.RAIL`, penalty weight 1)
==================  ===================================================================================================

Data. ``--data real``: the 21 CommonRoad US-101 scenes, split as ``reproduce_paper.py`` splits them (sorted file names,
every 4th to validation: 16 / 5). ``--data synthetic``: the embedded IDM + MOBIL traffic, training on the recording
of generator seed 0 and validating on the recording of seed 1 (other vehicles, same driver population); there a
working learner should approach the IDM + MOBIL baseline, which *is* the data's driver model.

Each run writes ``runs/<variant>_seed<k>.json`` under ``--out`` and is skipped when that file exists, so an
interrupted ablation resumes where it stopped. ``table.md`` / ``table.json`` aggregate whatever runs exist.

Run (from the repository root)::

    python benchmarks/realism/ablation_realism.py --data real --variants default,sampled,squash,zscore,selfnorm
    python benchmarks/realism/ablation_realism.py --data synthetic --variants default,squash+zscore,bconly
    python benchmarks/realism/ablation_realism.py --data real --table-only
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
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(REPO / "benchmarks"), str(REPO / "benchmarks" / "realism")]  # provenance; reproduce_paper
REAL_DATA = REPO / ".." / "shared" / "data" / "ngsim_us101_commonroad"
HORIZONS = (1, 2, 3, 4)

#: The settings every variant starts from: the library's defaults before issue 9 (clipped Gaussian, the discriminator on the
#: clipped action, expert statistics, raw actions), spelled out so that the table keeps its meaning as defaults move.
BASE: dict[str, Any] = {
    "discriminator_action": "applied",
    "discriminator_obs_normalization": "expert",
    "discriminator_normalize_actions": False,
    "policy_kwargs": {"squash_actions": False},
}

COMPONENTS: dict[str, dict[str, Any]] = {
    "default": {},
    "sampled": {"discriminator_action": "sampled"},
    "squash": {"policy_kwargs": {"squash_actions": True}},
    "zscore": {"discriminator_normalize_actions": True},
    "selfnorm": {"discriminator_obs_normalization": "policy"},
    # the preset's own values of the keys BASE spells out (explicit arguments win over a preset)
    "original": {"preset": "original", "discriminator_action": "sampled", "discriminator_obs_normalization": "policy"},
    "bc": {"bc": True},
    "bconly": {"bconly": True},
    "rail": {"rail": True},
}


def variant_kwargs(variant: str) -> dict[str, Any]:
    """Merge the components of a ``+``-joined variant name into constructor settings (plus bc/bconly/rail flags)."""
    merged: dict[str, Any] = {k: dict(v) if isinstance(v, dict) else v for k, v in BASE.items()}
    for part in variant.split("+"):
        if part not in COMPONENTS:
            raise SystemExit(f"unknown variant component {part!r} in {variant!r}; known: {sorted(COMPONENTS)}")
        for key, value in COMPONENTS[part].items():
            if isinstance(value, dict):
                merged[key] = {**merged.get(key, {}), **value}
            else:
                merged[key] = value
    return merged


#: Per worker process: (train, validation, simulator over train, simulator over validation) of a data set, built once.
_DATA_CACHE: dict[str, tuple[list[Any], list[Any], Any, Any]] = {}


def cached_data(which: str) -> tuple[list[Any], list[Any], Any, Any]:
    """Scenes and simulators of a data set, built once per process (building the roadways is most of a run's setup)."""
    if which not in _DATA_CACHE:
        from sb3_psgail.sim.simulator import Simulator

        train, val = load_data(which)
        _DATA_CACHE[which] = (train, val, Simulator(train), Simulator(val))
    return _DATA_CACHE[which]


def load_data(which: str) -> tuple[list[Any], list[Any]]:
    """Training and validation scenes."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # skipped short vehicles; counted in each run's record
        if which == "real":
            from reproduce_paper import load_split

            return load_split(str(REAL_DATA))
        from sb3_psgail.data.synthetic import synthetic_scenes

        return list(synthetic_scenes(seed=0)), list(synthetic_scenes(seed=1))


def evaluation_row(df: pd.DataFrame) -> dict[str, float]:
    """The table's metrics of one evaluation."""
    from sb3_psgail.evaluation import emergent_rates, rmse_by_horizon

    table = rmse_by_horizon(df, list(HORIZONS))
    row = {f"rmse_pos_{h:g}s": float(v) for h, v in zip(table.index, table["rmse_position"], strict=True)}
    row.update({f"rmse_speed_{h:g}s": float(v) for h, v in zip(table.index, table["rmse_speed"], strict=True)})
    row["hard_accel_frac"] = float(np.mean(np.abs(df["accel"].to_numpy()) > 3.0))
    row["logged_hard_accel_frac"] = float(np.mean(np.abs(df["logged_accel"].to_numpy()) > 3.0))
    row.update(emergent_rates(df))
    return row


def evaluate_on(args: argparse.Namespace, method: Any) -> dict[str, float]:
    from sb3_psgail.evaluation import evaluate

    sim = cached_data(args.data)[3]
    df = evaluate(method, None, simulator=sim, n_controlled="all", n_rollouts=args.eval_rollouts, horizon=args.horizon, seed=1)
    return evaluation_row(df)


def train_one(args_dict: dict[str, Any], variant: str, seed: int) -> dict[str, Any]:
    """Train and evaluate one cell (in a worker process)."""
    import torch as th
    from stable_baselines3.common.logger import configure

    from sb3_psgail.adversarial import PSGAIL, RAIL
    from sb3_psgail.experts.demonstrations import extract_demonstrations
    from sb3_psgail.envs import DrivingVecEnv

    th.set_num_threads(1)
    args = argparse.Namespace(**args_dict)
    t0 = time.perf_counter()
    train, _, sim, _ = cached_data(args.data)
    env = DrivingVecEnv(train, n_slots=args.n_slots, agents_per_scene=1, horizon=args.horizon, seed=seed, simulator=sim)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        demos = extract_demonstrations(train, simulator=env.sim)
    settings = variant_kwargs(variant)
    bc, bconly, rail = settings.pop("bc", False), settings.pop("bconly", False), settings.pop("rail", False)
    top = min(args.curriculum_max, env.max_agents_per_scene)
    n_stages = len(range(args.curriculum_start, top + 1, 10)) or 1
    curriculum = {
        "start": min(args.curriculum_start, top),
        "increment": 10,
        "every_n_iterations": max(1, args.iterations // n_stages),
        "max_agents": top,
    }
    discriminator = {**settings.pop("discriminator_trainer_kwargs", {}), "n_epochs": args.disc_epochs, "batch_size": 1000}
    cls: Any = RAIL if rail else PSGAIL
    env.set_agents_per_scene(curriculum["start"])
    model = cls(
        "MlpGruPolicy",
        env,
        demos,
        curriculum=curriculum,
        n_steps=args.n_steps,
        batch_size=1000,
        discriminator_trainer_kwargs=discriminator,
        bc_epochs=args.bc_epochs if bc else 0,
        seed=seed,
        device="cpu",
        **settings,
    )
    log_dir = Path(args.out) / "logs" / f"{variant}_seed{seed}"
    model.set_logger(configure(str(log_dir), ["csv"]))
    bc_result = None
    if bconly:
        bc_result = model.pretrain_bc(args.bc_epochs)
    else:
        model.learn(args.iterations * args.n_slots * args.n_steps)
    train_s = time.perf_counter() - t0
    evaluation = evaluate_on(args, model)
    curves: dict[str, list[float]] = {}
    progress = log_dir / "progress.csv"
    if progress.exists() and progress.stat().st_size > 0:
        log = pd.read_csv(progress)
        for key in ("diag/accel_at_bound", "diag/hard_accel_frac", "diag/disc_accel_sensitivity", "diag/action_std_accel"):
            if key in log.columns:
                curves[key] = [float(v) for v in log[key].dropna().to_numpy()]
    from sb3_psgail.evaluation.provenance import provenance

    return {
        "variant": variant,
        "seed": seed,
        # the host, builds, threads and kernels of this worker: one seed is one draw per host
        "provenance": provenance(),
        "train_s": train_s,
        "total_s": time.perf_counter() - t0,
        "n_iterations": int(model.n_iterations),
        "expert_pairs": int(sum(len(d) for d in demos)),
        "bc": None if bc_result is None else {"nll": bc_result.nll, "action_mse": bc_result.action_mse},
        "evaluation": evaluation,
        "curves": curves,
    }


def baselines(args: argparse.Namespace) -> dict[str, dict[str, float]]:
    """Constant velocity and IDM + MOBIL on the same instances (cached in ``baselines.json``)."""
    path = Path(args.out) / "baselines.json"
    if path.exists():
        return json.loads(path.read_text())
    from sb3_psgail.evaluation import BASELINES

    out = {name: evaluate_on(args, BASELINES[name]()) for name in ("constant_velocity", "idm_mobil")}
    path.write_text(json.dumps(out, indent=2))
    return out


COLUMNS = [
    ("hard_accel_frac", "\\|accel\\| > 3 m/s²", "{:.3f}"),
    ("hard_brake_rate", "hard brake", "{:.3f}"),
    ("collision_rate", "collision", "{:.3f}"),
    ("offroad_rate", "offroad", "{:.3f}"),
    ("rmse_pos_1s", "RMSE @1 s [m]", "{:.2f}"),
    ("rmse_pos_2s", "@2 s", "{:.2f}"),
    ("rmse_pos_3s", "@3 s", "{:.2f}"),
    ("rmse_pos_4s", "@4 s", "{:.2f}"),
]


def write_table(args: argparse.Namespace) -> str:
    """Aggregate every finished run (mean ± std over seeds) with the baselines into table.md and table.json."""
    out = Path(args.out)
    records = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    base = baselines(args)
    rows: dict[str, dict[str, Any]] = {}
    for rec in records:
        rows.setdefault(rec["variant"], {"seeds": [], "evals": [], "train_s": []})
        rows[rec["variant"]]["seeds"].append(rec["seed"])
        rows[rec["variant"]]["evals"].append(rec["evaluation"])
        rows[rec["variant"]]["train_s"].append(rec["train_s"])
    header = "| variant | seeds | " + " | ".join(c[1] for c in COLUMNS) + " | train s |"
    lines = [header, "|" + "---|" * (len(COLUMNS) + 3)]
    summary: dict[str, Any] = {}
    for variant, row in rows.items():
        cells, stats = [], {}
        for key, _, fmt in COLUMNS:
            vals = np.array([e[key] for e in row["evals"]], dtype=float)
            stats[key] = {"mean": float(vals.mean()), "std": float(vals.std()), "values": vals.tolist()}
            cells.append(f"{fmt.format(vals.mean())} ± {fmt.format(vals.std())}" if len(vals) > 1 else fmt.format(vals[0]))
        summary[variant] = {"seeds": row["seeds"], **stats}
        seeds = ",".join(str(s) for s in sorted(row["seeds"]))
        lines.append(f"| {variant} | {seeds} | " + " | ".join(cells) + f" | {np.mean(row['train_s']):.0f} |")
    for name, ev in base.items():
        lines.append(f"| *{name}* | – | " + " | ".join(fmt.format(ev[key]) for key, _, fmt in COLUMNS) + " | – |")
    logged = next(iter(base.values()))["logged_hard_accel_frac"] if base else float("nan")
    text = "\n".join(lines) + f"\n\nThe log itself has |accel| > 3 m/s² on {logged:.4f} of the evaluated vehicle-steps.\n"
    (out / "table.md").write_text(text)
    from provenance import result_provenance

    table = {"config": vars(args), "variants": summary, "baselines": base, "provenance": result_provenance()}
    (out / "table.json").write_text(json.dumps(table, indent=2))
    return text


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--data", choices=("real", "synthetic"), default="real")
    p.add_argument("--variants", default="default")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--iterations", type=int, default=60)
    p.add_argument("--n-slots", type=int, default=50)
    p.add_argument("--n-steps", type=int, default=40)
    p.add_argument("--horizon", type=int, default=40)
    p.add_argument("--disc-epochs", type=int, default=10)
    p.add_argument("--curriculum-start", type=int, default=10)
    p.add_argument("--curriculum-max", type=int, default=30)
    p.add_argument("--bc-epochs", type=int, default=20)
    p.add_argument("--eval-rollouts", type=int, default=50)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=None)
    p.add_argument("--table-only", action="store_true")
    args = p.parse_args(argv)
    args.out = args.out or str(REPO / "benchmarks" / "results" / "ablation_realism" / args.data)
    out = Path(args.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    cmd = "python benchmarks/realism/ablation_realism.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    with (out / "commands.txt").open("a") as fh:
        fh.write(cmd + "\n")
    if not args.table_only:
        # seed-major: an interrupted ablation still has every variant at the first seeds
        jobs = [
            (v, int(s))
            for s in args.seeds.split(",")
            for v in args.variants.split(",")
            if not (out / "runs" / f"{v}_seed{int(s)}.json").exists()
        ]
        for v, _ in jobs:
            variant_kwargs(v)  # fail on a typo before any training
        config = {k: v for k, v in vars(args).items() if k not in ("variants", "seeds", "table_only")}
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            futures = {pool.submit(train_one, config, v, s): (v, s) for v, s in jobs}
            for fut in as_completed(futures):
                v, s = futures[fut]
                rec = fut.result()
                path = out / "runs" / f"{v}_seed{s}.json"
                tmp = path.with_suffix(".tmp")
                tmp.write_text(json.dumps(rec, indent=2))
                tmp.replace(path)
                ev = rec["evaluation"]
                print(
                    f"{v} seed {s}: {rec['train_s']:.0f} s, |a|>3 {ev['hard_accel_frac']:.3f}, "
                    f"RMSE@4s {ev['rmse_pos_4s']:.2f} m",
                    flush=True,
                )
    print(write_table(args))


if __name__ == "__main__":
    main()
