"""Reproduce the paper's comparison on real data: PS-GAIL (with curriculum) against single-agent GAIL and baselines.

Issue 5. Trains PS-GAIL and GAIL on the real NGSIM US-101 CommonRoad scenes, several seeds each, evaluates every
model and the baselines (logged replay, constant velocity, IDM + MOBIL) on held-out validation scenes with all
vehicles and with 1, 5, 10, 20 vehicles controlled, and writes per-model results, a mean ± std table over seeds, the
paper's three figures, the trained models and a ``run.json`` of provenance.

**Split (by scene).** The CommonRoad files are sorted by file name (plain string order, as ``load_scenes`` reads a
folder) and every 4th one, i.e. sorted index ``i`` with ``i % 4 == 3``, goes to validation: 16 training and 5
validation scenes for the 21 files. Expert demonstrations are extracted from the training scenes only.

**Horizon.** The scenes last 4.8-16.6 s, so the paper's 20 s episodes cannot fit. Training and evaluation use 40
steps (4 s) after 5 priming frames: the shortest file (49 frames) still holds a 46-frame window, so every scene
serves, and RMSE is reported at 1, 2, 3 and 4 s. ``n_steps`` defaults to the horizon, so each iteration collects
whole episodes.

**Scales.**

- ``--scale small`` (default): batch 4 000 pairs (100 slots x 40 steps), 300 phase-1 iterations with the curriculum
  10 -> 30 agents (+10 every 100), then 50 fine-tune iterations (gamma 0.99, batch 8 000, 30 agents), 20 discriminator
  epochs. Measured with ``--disc-epochs 10``: 34 min for 3 seeds x 2 methods plus evaluation on a shared 2-core
  machine (2 workers, load ~2.4); the default 20 epochs take longer, within an hour or two.
- ``--scale paper``: the paper's settings (REFERENCE section 5, ``PAPER_SCHEDULE``): batch 10 000 (250 x 40), 1000
  iterations at gamma 0.95 with 10 -> 50 agents (+10 every 200), then 200 fine-tune iterations at gamma 0.99 with
  batch 40 000 and 100 agents, 40 discriminator epochs of batch 2 000. The real scenes cannot serve 50 or 100 agents per
  scene over a 4 s window (at most 45 in any training window), so both are capped at the training env's
  ``max_agents_per_scene`` and ``run.json`` records the cap. Meant for a machine with time or a GPU.

Every setting can be overridden by a flag (``--iterations``, ``--seeds``, ``--n-slots``, ``--n-steps``,
``--disc-epochs``, ...). With ``--curriculum-every`` unset the curriculum's stages are spread evenly over the
phase-1 iterations (1000 / 5 stages = 200 for the paper). GAIL always controls one vehicle per scene instance, in
both phases.

**Evaluation.** Every method is rolled out from the same sampled instances of the validation scenes (evaluation
seed 0): deterministic actions for the RMSE and rate metrics, and ``--realism-samples`` stochastic rollouts of a
subset of instances with all vehicles controlled for the WOSAC-style realism meta-metric. Figures 1 and 2 use the
all-controlled evaluation; Fig. 3 sweeps the number controlled. Trained methods are averaged over seeds (figures show
the mean; the tables give mean ± std).

Run (from the repository root)::

    python benchmarks/realism/reproduce_paper.py --scale small
    python benchmarks/realism/reproduce_paper.py --scale small --iterations 2 --finetune-iterations 1 --out /tmp/smoke  # smoke
    python benchmarks/realism/reproduce_paper.py --scale paper --workers 4 --out benchmarks/results/reproduce_paper
"""

from __future__ import annotations

import os

# one BLAS/OpenMP thread per process, set before numpy and torch load: the trainings run side by side as processes
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402
import multiprocessing as mp  # noqa: E402
import platform  # noqa: E402
import shlex  # noqa: E402
import sys  # noqa: E402
import threading  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "benchmarks"))  # provenance
DEFAULT_DATA = REPO / ".." / "shared" / "data" / "ngsim_us101_commonroad"
#: Baselines evaluated next to the trained methods (the random driver is a test floor, not a paper baseline).
BASELINE_NAMES = ("logged_replay", "constant_velocity", "idm_mobil")
ALGOS = ("psgail", "gail")
#: Every method the script can train: PS-GAIL, GAIL, behaviour cloning alone, and reward-augmented PS-GAIL.
KNOWN_ALGOS = ("psgail", "gail", "bc", "rail")
#: Validation gets the scenes whose index in sorted file-name order is ``VAL_OFFSET`` modulo ``VAL_EVERY``.
VAL_EVERY = 4
VAL_OFFSET = 3
N_CONTROLLED: tuple[int | str, ...] = (1, 5, 10, 20, "all")

#: Defaults of each scale; flags override any of them.
SCALES: dict[str, dict[str, Any]] = {
    "small": {
        "iterations": 300,
        "finetune_iterations": 50,
        "n_slots": 100,
        "n_steps": 40,
        "finetune_n_steps": 80,
        "disc_epochs": 20,
        "disc_batch_size": 1000,
        "curriculum_start": 10,
        "curriculum_increment": 10,
        "curriculum_max": 30,
        "finetune_agents": 30,
        "seeds": 3,
        "eval_rollouts": 100,
        "realism_rollouts": 30,
        "realism_samples": 8,
    },
    "paper": {
        "iterations": 1000,
        "finetune_iterations": 200,
        "n_slots": 250,
        "n_steps": 40,
        "finetune_n_steps": 160,
        "disc_epochs": 40,
        "disc_batch_size": 2000,
        "curriculum_start": 10,
        "curriculum_increment": 10,
        "curriculum_max": 50,
        "finetune_agents": 100,
        "seeds": 3,
        "eval_rollouts": 1000,
        "realism_rollouts": 100,
        "realism_samples": 16,
    },
}


@dataclasses.dataclass
class Config:
    """Everything a run depends on (written to ``run.json``)."""

    scale: str
    """``small`` or ``paper``: the defaults the flags start from"""
    data: str
    """folder of CommonRoad XML files"""
    out: str
    """output folder"""
    seeds: list[int]
    """training seeds (each method is trained once per seed)"""
    algos: list[str]
    """trained methods"""
    iterations: int
    """phase-1 policy iterations (gamma 0.95, curriculum for PS-GAIL)"""
    finetune_iterations: int
    """phase-2 iterations (gamma 0.99, ``finetune_n_steps``, ``finetune_agents``); 0 skips the phase"""
    n_slots: int
    """env slots = controlled vehicles per step in total"""
    n_steps: int
    """steps per slot per phase-1 iteration (batch = n_slots x n_steps)"""
    finetune_n_steps: int
    """steps per slot per fine-tune iteration"""
    horizon: int
    """steps per episode, training and evaluation (10 Hz)"""
    prime_steps: int
    """logged frames before the start of each episode"""
    disc_epochs: int
    """discriminator epochs per policy iteration"""
    disc_batch_size: int
    """discriminator batch, half expert half policy"""
    curriculum_start: int
    """PS-GAIL agents per scene at iteration 0"""
    curriculum_increment: int
    """agents added per curriculum stage"""
    curriculum_every: int | None
    """iterations per stage (None: the stages spread evenly over ``iterations``)"""
    curriculum_max: int
    """most agents per scene asked for (capped at what the training scenes serve)"""
    finetune_agents: int
    """PS-GAIL agents per scene in the fine-tune (capped likewise)"""
    gamma: float
    """phase-1 discount"""
    finetune_gamma: float
    """phase-2 discount"""
    target_kl: float
    """TRPO trust region"""
    eval_rollouts: int
    """instances per number of controlled vehicles"""
    realism_rollouts: int
    """instances of the realism evaluation (all controlled)"""
    realism_samples: int
    """stochastic simulations per realism instance (0 skips the realism score)"""
    eval_seed: int
    """seed of the sampled evaluation instances (the same for every method)"""
    workers: int
    """training/evaluation processes side by side (each single-threaded)"""
    preset: str | None = None
    """a name of ``sb3_psgail.adversarial.PRESETS`` applied to every trained method (None: the library defaults)"""
    bc_epochs: int = 0
    """behaviour-cloning warm start of PS-GAIL / GAIL / RAIL (epochs; 0: none); the ``bc`` method always clones"""
    checkpoint_every: int = 25
    """iterations between checkpoints (``models/<name>.ckpt.zip``): a killed run resumes from the last one"""


# ----------------------------------------------------------------------------------------------------------------------
# data
def split_scenes(scenes: list[Any]) -> tuple[list[Any], list[Any]]:
    """Train and validation scenes by the documented rule (sorted file names, every 4th to validation).

    :param scenes: scenes of one folder (any order)
    :return: ``(train, validation)``, each in sorted file-name order
    """
    named = sorted(scenes, key=lambda s: Path(s.source or s.scene_id).name)
    names = [Path(s.source or s.scene_id).name for s in named]
    if len(set(names)) != len(names):
        raise ValueError(f"scene file names are not unique, so the split by name is ambiguous: {names}")
    val = [s for i, s in enumerate(named) if i % VAL_EVERY == VAL_OFFSET]
    train = [s for i, s in enumerate(named) if i % VAL_EVERY != VAL_OFFSET]
    return train, val


def scene_name(scene: Any) -> str:
    """The scene's file name."""
    return Path(scene.source or scene.scene_id).name


def load_split(data: str) -> tuple[list[Any], list[Any]]:
    """Load the folder (through the scene cache) and split it."""
    from sb3_psgail.data import load_scenes

    scenes = load_scenes(data)
    return split_scenes(list(scenes))


# ----------------------------------------------------------------------------------------------------------------------
# training
def curriculum_for(cfg: Config, most: int) -> tuple[dict[str, int], dict[str, Any]]:
    """PS-GAIL's curriculum kwargs, capped at ``most`` agents per scene, and a note of what was capped.

    :param cfg: the run configuration
    :param most: the training env's ``max_agents_per_scene``
    :return: ``(curriculum kwargs, caps)``
    """
    n_stages = math.ceil((cfg.curriculum_max - cfg.curriculum_start) / max(cfg.curriculum_increment, 1)) + 1
    every = cfg.curriculum_every or max(1, cfg.iterations // n_stages)
    top = min(cfg.curriculum_max, most)
    start = min(cfg.curriculum_start, top)
    caps = {
        "max_agents_per_scene_train": most,
        "curriculum_max_requested": cfg.curriculum_max,
        "curriculum_max_used": top,
        "curriculum_every_used": every,
        "finetune_agents_requested": cfg.finetune_agents,
        "finetune_agents_used": min(cfg.finetune_agents, most),
    }
    return {"start": start, "increment": cfg.curriculum_increment, "every_n_iterations": every, "max_agents": top}, caps


def _csv_logger(folder: Path) -> Any:
    from stable_baselines3.common.logger import configure

    return configure(str(folder), ["csv"])


def _read_progress(folder: Path) -> dict[str, Any]:
    """Last and first values of the training curves worth reporting."""
    path = folder / "progress.csv"
    if not path.is_file():
        return {}
    df = pd.read_csv(path)
    keys = ["disc/wasserstein", "rollout/ep_rew_wrapped_mean", "train/kl_divergence_loss", "curriculum/agents_per_scene"]
    out: dict[str, Any] = {"rows": len(df)}
    for k in keys:
        if k in df.columns and df[k].notna().any():
            col = df[k].dropna()
            out[k] = {"first": float(col.iloc[0]), "last": float(col.iloc[-1])}
    return out


def _checkpointer(path: Path, progress: Path, every: int, phase: int) -> Any:
    """An SB3 callback saving the model (atomically) and its progress every ``every`` iterations."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Checkpoint(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_start(self) -> None:
            n = int(self.model.n_iterations)  # type: ignore[attr-defined]
            if n > 0 and n % every == 0:
                self.model.save(path)
                tmp = progress.with_suffix(".tmp")
                tmp.write_text(json.dumps({"phase": phase, "iterations": n}))
                tmp.replace(progress)

    return Checkpoint()


def train_one(cfg_dict: dict[str, Any], algo: str, seed: int) -> dict[str, Any]:
    """Train one model (phase 1, then the fine-tune), save it, and evaluate the saved zip on the validation scenes.

    Runs in a worker process.

    :param cfg_dict: the :class:`Config` as a dict
    :param algo: one of :data:`KNOWN_ALGOS`
    :param seed: training seed
    :return: training record (timings, caps, curves) and the evaluation as dicts
    """
    import torch as th

    from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL
    from sb3_psgail.experts.demonstrations import extract_demonstrations
    from sb3_psgail.envs import DrivingVecEnv

    th.set_num_threads(1)
    cfg = Config(**cfg_dict)
    out = Path(cfg.out)
    name = f"{algo}_seed{seed}"
    log_dir = out / "train_logs" / name
    model_path = out / "models" / f"{name}.zip"
    t0 = time.perf_counter()
    train, _ = load_split(cfg.data)
    start_agents = 1
    env = DrivingVecEnv(
        train, n_slots=cfg.n_slots, agents_per_scene=1, horizon=cfg.horizon, prime_steps=cfg.prime_steps, seed=seed
    )
    curriculum, caps = curriculum_for(cfg, env.max_agents_per_scene)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the short-vehicle warning; the report below records the counts
        demos, report = extract_demonstrations(train, simulator=env.sim, return_report=True)
    common: dict[str, Any] = {
        "n_steps": cfg.n_steps,
        "gamma": cfg.gamma,
        "target_kl": cfg.target_kl,
        "batch_size": min(1000, cfg.n_steps * cfg.n_slots),
        "discriminator_trainer_kwargs": {"n_epochs": cfg.disc_epochs, "batch_size": cfg.disc_batch_size},
        "seed": seed,
        "device": "cpu",
        "verbose": 0,
    }
    if cfg.preset is not None:
        common["preset"] = cfg.preset
    if algo in ("psgail", "rail", "bc"):
        start_agents = curriculum["start"]
        env.set_agents_per_scene(start_agents)
    cls: Any = {"psgail": PSGAIL, "gail": GAIL, "bc": PSGAIL, "rail": RAIL}[algo]
    ckpt = out / "models" / f"{name}.ckpt.zip"
    progress_file = out / "models" / f"{name}.progress.json"
    done = json.loads(progress_file.read_text()) if progress_file.exists() and ckpt.exists() else {"phase": 1, "iterations": 0}
    resumed_from = dict(done)
    phase1_s = phase2_s = 0.0
    setup_s = time.perf_counter() - t0
    if algo == "bc":
        model: Any = PSGAIL("MlpGruPolicy", env, demos, **common)
        t1 = time.perf_counter()
        model.pretrain_bc(cfg.bc_epochs or 20)
        phase1_s = time.perf_counter() - t1
        model.save(model_path)
    else:
        bc = {"bc_epochs": cfg.bc_epochs}
        if done["phase"] == 1 and done["iterations"] == 0:
            kw = {"curriculum": curriculum} if algo != "gail" else {}
            model = cls("MlpGruPolicy", env, demos, **kw, **bc, **common)
        else:
            model = cls.load(ckpt, env=env, demonstrations=demos, device="cpu")
        if done["phase"] == 1:
            model.set_logger(_csv_logger(log_dir / f"phase1_from{done['iterations']}"))
            t1 = time.perf_counter()
            left = cfg.iterations - int(model.n_iterations)
            model.learn(
                left * cfg.n_slots * cfg.n_steps,
                callback=_checkpointer(ckpt, progress_file, cfg.checkpoint_every, phase=1),
                reset_num_timesteps=done["iterations"] == 0,
            )
            phase1_s = time.perf_counter() - t1
            model.save(model_path)
            model.save(ckpt)
            progress_file.write_text(json.dumps({"phase": 2, "iterations": int(model.n_iterations)}))
        if cfg.finetune_iterations > 0:
            extra: dict[str, Any] = {
                "gamma": cfg.finetune_gamma,
                "n_steps": cfg.finetune_n_steps,
                "batch_size": min(1000, cfg.finetune_n_steps * cfg.n_slots),
            }
            if algo != "gail":
                # the fine-tune controls a fixed number of agents: no curriculum, the (capped) paper count
                extra.update(curriculum=None, agents_per_scene=caps["finetune_agents_used"])
            model = cls.load(ckpt, env=env, demonstrations=demos, device="cpu", **extra)
            model.set_logger(_csv_logger(log_dir / f"finetune_from{int(model.n_iterations)}"))
            t2 = time.perf_counter()
            left = cfg.iterations + cfg.finetune_iterations - int(model.n_iterations)
            model.learn(
                left * cfg.n_slots * cfg.finetune_n_steps,
                callback=_checkpointer(ckpt, progress_file, cfg.checkpoint_every, phase=2),
                reset_num_timesteps=False,
            )
            phase2_s = time.perf_counter() - t2
            model.save(model_path)
    n_iter = int(model.n_iterations)
    env.close()
    training = {
        "algo": algo,
        "seed": seed,
        "model": str(model_path.relative_to(out)),
        "model_bytes": model_path.stat().st_size,
        "n_iterations": n_iter,
        "phase1_iterations": cfg.iterations,
        "finetune_iterations": cfg.finetune_iterations,
        "setup_s": setup_s,
        "phase1_s": phase1_s,
        "finetune_s": phase2_s,
        "phase1_s_per_iteration": phase1_s / max(cfg.iterations, 1),
        "finetune_s_per_iteration": phase2_s / max(cfg.finetune_iterations, 1),
        "start_agents_per_scene": start_agents,
        "resumed_from": resumed_from,
        "preset": cfg.preset,
        "bc_epochs": cfg.bc_epochs if algo != "bc" else (cfg.bc_epochs or 20),
        "curriculum": curriculum if algo in ("psgail", "rail") else None,
        "caps": caps,
        "expert_pairs": int(sum(len(d) for d in demos)),
        "demonstrations": report.as_dict(),
        "curves_phase1": _read_progress(log_dir / "phase1_from0"),
        "curves_finetune": _read_progress(log_dir / f"finetune_from{cfg.iterations}"),
    }
    # evaluate the zip as saved, not the object in memory: this also checks the round trip
    loaded = cls.load(model_path, device="cpu")
    t3 = time.perf_counter()
    evaluation = evaluate_method(cfg, loaded, name, stochastic_realism=True)
    training["eval_s"] = time.perf_counter() - t3
    training["total_s"] = time.perf_counter() - t0
    return {"name": name, "method": algo, "seed": seed, "training": training, "evaluation": evaluation}


# ----------------------------------------------------------------------------------------------------------------------
# evaluation
def serviceable_counts(cfg: Config, val: list[Any], sim: Any) -> tuple[list[Any], int]:
    """The counts of :data:`N_CONTROLLED` some validation window can serve, and the most any window can."""
    from sb3_psgail.envs import DrivingVecEnv

    probe = DrivingVecEnv(val, n_slots=1, horizon=cfg.horizon, prime_steps=cfg.prime_steps, simulator=sim)
    most = probe.max_agents_per_scene
    return [n for n in N_CONTROLLED if n == "all" or int(n) <= most], most


def evaluate_method(cfg: Config, method: Any, name: str, stochastic_realism: bool) -> dict[str, Any]:
    """Evaluate one method on the validation scenes at every serviceable count (and the realism score).

    :param cfg: the run configuration
    :param method: a model or a driver
    :param name: its name in the results
    :param stochastic_realism: sample the model's actions in the realism rollouts (models; drivers ignore it)
    :return: ``{"by_n_controlled": {label: EvaluationResult dict}, "distinct_windows": {label: int}}``
    """
    from sb3_psgail.evaluation import evaluate, rmse_vs_n_controlled, summarize
    from sb3_psgail.sim.simulator import Simulator

    _, val = load_split(cfg.data)
    sim = Simulator(val)
    counts, _ = serviceable_counts(cfg, val, sim)
    kwargs: dict[str, Any] = {"n_rollouts": cfg.eval_rollouts, "horizon": cfg.horizon, "seed": cfg.eval_seed}
    kwargs.update(prime_steps=cfg.prime_steps, simulator=sim, method=name)
    frames: dict[str, pd.DataFrame] = {}

    def keep(*args: Any, **kw: Any) -> pd.DataFrame:
        df = evaluate(*args, **kw)
        frames[str(kw["n_controlled"])] = df
        return df

    sweep = rmse_vs_n_controlled(method, None, counts, evaluate_fn=keep, **kwargs)
    results: dict[str, Any] = {}
    for label, df in frames.items():  # once per count
        res = summarize(df, name, realism=False, rmse_vs_n_controlled=sweep if label == "all" else None)
        results[label] = res.to_dict()
    if cfg.realism_samples > 0:
        real = evaluate(
            method,
            None,
            n_controlled="all",
            n_samples=cfg.realism_samples,
            deterministic=not stochastic_realism,
            **{**kwargs, "n_rollouts": cfg.realism_rollouts},
        )
        results["all"]["realism"] = summarize(real, name).realism
        results["all"]["config"]["realism_rollouts"] = cfg.realism_rollouts
        results["all"]["config"]["realism_samples"] = cfg.realism_samples
        results["all"]["config"]["realism_deterministic"] = not stochastic_realism
    windows = {label: int(df.groupby(["scene_index", "start_frame"]).ngroups) for label, df in frames.items()}
    return {"by_n_controlled": results, "distinct_windows": windows}


def evaluate_baseline(cfg_dict: dict[str, Any], name: str) -> dict[str, Any]:
    """Evaluate one baseline driver (in a worker process)."""
    from sb3_psgail.evaluation import BASELINES

    cfg = Config(**cfg_dict)
    t0 = time.perf_counter()
    evaluation = evaluate_method(cfg, BASELINES[name](), name, stochastic_realism=False)
    return {
        "name": name,
        "method": name,
        "seed": None,
        "training": {"eval_s": time.perf_counter() - t0},
        "evaluation": evaluation,
    }


# ----------------------------------------------------------------------------------------------------------------------
# aggregation
def _flat_metrics(res: dict[str, Any]) -> dict[str, float]:
    """One result's headline numbers as flat ``name -> value`` (RMSE at each horizon, mean RMSE, rates, realism)."""
    out: dict[str, float] = {}
    table = res["rmse_by_horizon"]
    for i, h in enumerate(table["horizon_s"]):
        for q in ("position", "lane_offset", "speed"):
            out[f"rmse_{q}_{float(h):g}s"] = float(table[f"rmse_{q}"][i])
    out.update({f"mean_{k}": float(v) for k, v in res["mean_rmse"].items()})
    out.update({k: float(v) for k, v in res["rates"].items()})
    out.update({f"expert_{k}": float(v) for k, v in res["expert_rates"].items()})
    if res.get("realism"):
        out["realism_meta_metric"] = float(res["realism"]["meta_metric"])
    return out


def aggregate(records: list[dict[str, Any]]) -> pd.DataFrame:
    """Mean, std and count over seeds of every metric, per method and number of controlled vehicles.

    :return: long table: ``method, n_controlled, metric, mean, std, n_seeds, values``
    """
    rows = []
    for rec in records:  # once per model or baseline
        for label, res in rec["evaluation"]["by_n_controlled"].items():
            for metric, value in _flat_metrics(res).items():
                rows.append(
                    {"method": rec["method"], "seed": rec["seed"], "n_controlled": label, "metric": metric, "value": value}
                )
    df = pd.DataFrame(rows)
    grouped = df.groupby(["method", "n_controlled", "metric"], sort=False)["value"]
    table = grouped.agg(mean="mean", std=lambda v: float(np.std(v, ddof=1)) if len(v) > 1 else 0.0, n_seeds="count")
    table["values"] = grouped.agg(lambda v: json.dumps([round(float(x), 6) for x in v]))
    return table.reset_index()


def mean_results(records: list[dict[str, Any]], label: str = "all") -> list[Any]:
    """One :class:`EvaluationResult` per method at ``label`` controlled, averaged over seeds (for the figures)."""
    from sb3_psgail.evaluation import EvaluationResult

    by_method: dict[str, list[Any]] = {}
    for rec in records:
        res = rec["evaluation"]["by_n_controlled"].get(label)
        if res is not None:
            by_method.setdefault(rec["method"], []).append(EvaluationResult.from_dict(res))
    out = []
    for method, items in by_method.items():  # once per method
        first = items[0]

        def mean_dict(get: Any, items: list[Any] = items) -> dict[str, float]:
            return {k: float(np.mean([get(r)[k] for r in items])) for k in get(items[0])}

        sweep = None
        if first.rmse_vs_n_controlled is not None:
            frames = [r.rmse_vs_n_controlled for r in items]
            sweep = frames[0].copy()
            for col in ("mean_n_controlled", "rmse_position", "rmse_lane_offset", "rmse_speed"):
                sweep[col] = np.mean([f[col].to_numpy(dtype=float) for f in frames], axis=0)
        table = sum(r.rmse_by_horizon for r in items) / len(items)
        table["n_trajectories"] = first.rmse_by_horizon["n_trajectories"]
        out.append(
            EvaluationResult(
                method=method,
                rmse_by_horizon=table,
                rates=mean_dict(lambda r: r.rates),
                expert_rates=mean_dict(lambda r: r.expert_rates),
                mean_rmse=mean_dict(lambda r: r.mean_rmse),
                realism=mean_dict(lambda r: r.realism) if all(r.realism for r in items) else None,
                rmse_vs_n_controlled=sweep,
                config={
                    **first.config,
                    "method": method,
                    "averaged_over_seeds": [r.config.get("training_seed") for r in items],
                },
            )
        )
    return out


TABLE_METRICS = (
    ("rmse_position", "pos RMSE [m]"),
    ("rmse_lane_offset", "lane RMSE [m]"),
    ("rmse_speed", "speed RMSE [m/s]"),
)


def markdown_table(table: pd.DataFrame, label: str, horizons: list[str]) -> str:
    """Method x metric table at one number of controlled vehicles, ``mean ± std`` over seeds."""
    sub = table[table["n_controlled"] == label].set_index(["method", "metric"])
    methods = list(dict.fromkeys(sub.index.get_level_values(0)))
    cols: list[tuple[str, str]] = [(f"{m}_{h}", f"{lbl} @{h}") for m, lbl in TABLE_METRICS for h in horizons]
    cols += [("collision_rate", "collision"), ("offroad_rate", "offroad"), ("hard_brake_rate", "hard brake")]
    if (sub.index.get_level_values(1) == "realism_meta_metric").any():
        cols.append(("realism_meta_metric", "realism"))
    lines = ["| method | " + " | ".join(c[1] for c in cols) + " |", "|---" * (len(cols) + 1) + "|"]
    for method in methods:
        cells = []
        for key, _ in cols:
            if (method, key) not in sub.index:
                cells.append("–")
                continue
            row = sub.loc[(method, key)]
            fmt = "{:.3f}" if "rate" in key or "realism" in key else "{:.2f}"
            cell = fmt.format(row["mean"])
            if row["n_seeds"] > 1:
                cell += " ± " + fmt.format(row["std"])
            cells.append(cell)
        lines.append(f"| {method} | " + " | ".join(cells) + " |")
    expert = sub.xs("expert_collision_rate", level="metric")["mean"].iloc[0] if len(sub) else float("nan")
    off = sub.xs("expert_offroad_rate", level="metric")["mean"].iloc[0] if len(sub) else float("nan")
    hb = sub.xs("expert_hard_brake_rate", level="metric")["mean"].iloc[0] if len(sub) else float("nan")
    lines.append(f"\nLog (expert) on the same vehicle-steps: collision {expert:.3f}, offroad {off:.3f}, hard brake {hb:.3f}.")
    return "\n".join(lines)


# ----------------------------------------------------------------------------------------------------------------------
# provenance and the driver of the run
class LoadSampler:
    """Samples the 1-minute load average every ``period`` seconds in a background thread."""

    def __init__(self, period: float = 30.0) -> None:
        self.period = period
        self.samples: list[float] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            self.samples.append(os.getloadavg()[0])
            self._stop.wait(self.period)

    def __enter__(self) -> LoadSampler:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        self._thread.join()


def git_state() -> dict[str, Any]:
    """HEAD, the uncommitted files and a digest of the package's sources (the checkout is shared and may change)."""
    from provenance import git

    digest = hashlib.blake2b(digest_size=16)
    for path in sorted((REPO / "sb3_psgail").rglob("*.py")):  # every package source, in a fixed order
        digest.update(str(path.relative_to(REPO)).encode())
        digest.update(path.read_bytes())
    return {
        "commit": git("rev-parse", "HEAD"),
        "dirty_files": [line for line in git("status", "--porcelain").splitlines() if line],
        "package_source_digest": digest.hexdigest(),
    }


def _worker_init() -> None:
    """Fix a worker's threads and import every package module it uses now, so all its tasks run the same code."""
    import torch as th

    import sb3_psgail.adversarial
    import sb3_psgail.experts.demonstrations
    import sb3_psgail.envs
    import sb3_psgail.evaluation
    import sb3_psgail.sim.simulator  # noqa: F401

    th.set_num_threads(1)


def parse_args(argv: list[str] | None = None) -> tuple[Config, dict[str, Any]]:
    """The configuration from ``--scale`` defaults and the flags; also the flags given explicitly."""
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scale", choices=sorted(SCALES), default="small")
    p.add_argument("--data", default=str(DEFAULT_DATA.resolve()))
    p.add_argument("--out", default=None, help="output folder (default benchmarks/results/reproduce_<scale>)")
    p.add_argument("--seeds", default=None, help="number of seeds (0 .. N-1) or a comma list, e.g. 0,1,2")
    p.add_argument("--algos", default=",".join(ALGOS), help="trained methods, comma separated")
    int_flags = (*SCALES["small"].keys(), "curriculum_every")
    for key in int_flags:
        if key == "seeds":
            continue
        p.add_argument("--" + key.replace("_", "-"), type=int, default=None)
    p.add_argument("--horizon", type=int, default=40, help="steps per episode (4 s)")
    p.add_argument("--prime-steps", type=int, default=5)
    p.add_argument("--gamma", type=float, default=0.95)
    p.add_argument("--finetune-gamma", type=float, default=0.99)
    p.add_argument("--target-kl", type=float, default=0.01)
    p.add_argument("--eval-seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2, help="processes side by side (each single-threaded)")
    p.add_argument("--preset", default=None, help="a preset of sb3_psgail.adversarial.PRESETS for every trained method")
    p.add_argument("--bc-epochs", type=int, default=0, help="behaviour-cloning warm start epochs (0: none)")
    p.add_argument("--checkpoint-every", type=int, default=25, help="iterations between checkpoints")
    ns = p.parse_args(argv)
    base = dict(SCALES[ns.scale])
    given = {k: v for k, v in vars(ns).items() if k in base and v is not None and k != "seeds"}
    values = {**base, **given}
    values.pop("seeds")
    if ns.seeds is None:
        seeds = list(range(int(base["seeds"])))
    else:
        seeds = [int(s) for s in ns.seeds.split(",") if s] if "," in ns.seeds else list(range(int(ns.seeds)))
        given["seeds"] = ns.seeds
    algos = [a for a in ns.algos.split(",") if a]
    bad = [a for a in algos if a not in KNOWN_ALGOS]
    if bad:
        p.error(f"unknown algos {bad}; known: {list(KNOWN_ALGOS)}")
    cfg = Config(
        scale=ns.scale,
        data=ns.data,
        out=ns.out or str(REPO / "benchmarks" / "results" / f"reproduce_{ns.scale}"),
        seeds=seeds,
        algos=algos,
        horizon=ns.horizon,
        prime_steps=ns.prime_steps,
        gamma=ns.gamma,
        finetune_gamma=ns.finetune_gamma,
        target_kl=ns.target_kl,
        eval_seed=ns.eval_seed,
        workers=ns.workers,
        curriculum_every=ns.curriculum_every,
        preset=ns.preset,
        bc_epochs=ns.bc_epochs,
        checkpoint_every=ns.checkpoint_every,
        **{k: int(v) for k, v in values.items()},
    )
    if cfg.n_steps < 1 or cfg.n_slots < 1 or cfg.iterations < 1 or not cfg.seeds:
        p.error("n_steps, n_slots, iterations must be >= 1 and at least one seed given")
    return cfg, given


def run(cfg: Config, given: dict[str, Any]) -> dict[str, Any]:
    """Train, evaluate, aggregate and write everything; returns the ``run.json`` content."""
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    started = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    from provenance import machine_info

    machine = machine_info()
    git_start = git_state()
    _worker_init()  # the sequential path runs in this process
    t0 = time.perf_counter()
    train, val = load_split(cfg.data)  # also fills the scene cache before the workers start
    cfg_dict = dataclasses.asdict(cfg)
    tasks: list[tuple[Any, tuple[Any, ...]]] = [(train_one, (cfg_dict, a, s)) for a in cfg.algos for s in cfg.seeds]
    tasks += [(evaluate_baseline, (cfg_dict, b)) for b in BASELINE_NAMES]
    records: list[dict[str, Any]] = []
    # a finished model or baseline of an earlier, interrupted run of the same folder is not redone
    finished = out / "per_model"
    pending = []
    for fn, args in tasks:
        name = f"{args[1]}_seed{args[2]}" if fn is train_one else args[1]
        if (finished / f"{name}.json").exists():
            records.append(json.loads((finished / f"{name}.json").read_text()))
            print(f"kept {name} from an earlier run", flush=True)
        else:
            pending.append((fn, args))
    tasks = pending
    with LoadSampler() as sampler:
        if cfg.workers > 1:
            with ProcessPoolExecutor(
                max_workers=cfg.workers, mp_context=mp.get_context("spawn"), initializer=_worker_init
            ) as pool:
                futures = {pool.submit(fn, *args): args for fn, args in tasks}
                for fut in as_completed(futures):
                    rec = fut.result()
                    records.append(rec)
                    _save_record(out, rec)
                    print(f"[{time.perf_counter() - t0:7.0f} s] done {rec['name']}", flush=True)
        else:
            for fn, args in tasks:
                rec = fn(*args)
                records.append(rec)
                _save_record(out, rec)
                print(f"[{time.perf_counter() - t0:7.0f} s] done {rec['name']}", flush=True)
    order = {name: i for i, name in enumerate([*KNOWN_ALGOS, *BASELINE_NAMES])}
    records.sort(key=lambda r: (order[r["method"]], -1 if r["seed"] is None else r["seed"]))
    for rec in records:  # tag each result with its training seed before averaging
        for res in rec["evaluation"]["by_n_controlled"].values():
            res["config"]["training_seed"] = rec["seed"]
    write_outputs(cfg, records, out)
    wall = time.perf_counter() - t0
    import sb3_psgail
    from sb3_psgail.sim.simulator import Simulator

    defaults = SCALES[cfg.scale]
    used = {k: getattr(cfg, k) if k != "seeds" else len(cfg.seeds) for k in defaults}
    caps = next((r["training"]["caps"] for r in records if "caps" in r["training"]), None)
    counts, most_val = serviceable_counts(cfg, val, Simulator(val))
    git_end = git_state()
    run_info = {
        "command": shlex.join([sys.executable, *sys.argv]),
        "cwd": os.getcwd(),
        "git_commit": git_start["commit"],
        "git": {
            "at_start": git_start,
            "at_end": git_end,
            "package_sources_changed_during_run": git_start["package_source_digest"] != git_end["package_source_digest"],
            "note": "each worker imports the package modules it uses when it starts, so its trainings and evaluations "
            "ran the sources present then",
        },
        "started": started,
        "wall_s": wall,
        "machine": {
            **machine,
            "load_average_end": os.getloadavg(),
            "load_1min_samples_every_30s": {
                "mean": float(np.mean(sampler.samples)) if sampler.samples else None,
                "max": float(np.max(sampler.samples)) if sampler.samples else None,
                "n": len(sampler.samples),
            },
        },
        "versions": {"sb3_psgail": sb3_psgail.__version__, "python": platform.python_version(), **_versions()},
        "torch_threads_per_process": 1,
        "config": cfg_dict,
        "scale_defaults": defaults,
        "settings_used_vs_scale_defaults": {k: {"default": defaults[k], "used": used[k]} for k in defaults},
        "reduced_run": any(used[k] != defaults[k] for k in defaults),
        "flags_overriding_the_scale": given,
        "caps": caps,
        "split": {
            "rule": f"files sorted by name; sorted index i with i % {VAL_EVERY} == {VAL_OFFSET} -> validation",
            "train": [scene_name(s) for s in train],
            "validation": [scene_name(s) for s in val],
        },
        "evaluation": {
            "n_controlled": [str(c) for c in counts],
            "max_vehicles_per_validation_window": most_val,
            "horizon_steps": cfg.horizon,
            "horizon_s": cfg.horizon * 0.1,
            "deterministic_actions": True,
            "realism": "stochastic policy actions" if cfg.realism_samples > 0 else "skipped",
        },
        "per_model": [
            {"name": r["name"], **{k: v for k, v in r["training"].items() if k not in ("demonstrations",)}} for r in records
        ],
    }
    (out / "run.json").write_text(json.dumps(run_info, indent=2, default=_json_default))
    print(f"wrote {out} in {wall:.0f} s")
    return run_info


def _save_record(out: Path, rec: dict[str, Any]) -> None:
    """Write one finished model's (or baseline's) record at once, so an interrupted run keeps it."""
    folder = out / "per_model"
    folder.mkdir(parents=True, exist_ok=True)
    tmp = folder / f"{rec['name']}.json.tmp"
    tmp.write_text(json.dumps(rec, indent=2, default=_json_default))
    tmp.replace(folder / f"{rec['name']}.json")


def _versions() -> dict[str, str]:
    import stable_baselines3
    import torch

    return {"torch": torch.__version__, "stable_baselines3": stable_baselines3.__version__, "numpy": np.__version__}


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, (tuple, set)):
        return list(value)
    return str(value)


def write_outputs(cfg: Config, records: list[dict[str, Any]], out: Path) -> None:
    """Per-model JSON, the aggregate JSON/CSV/markdown, the mean results in the package's format and the figures."""
    from sb3_psgail.evaluation import plot_all, save_results

    per_model = out / "per_model"
    per_model.mkdir(parents=True, exist_ok=True)
    for rec in records:  # once per model or baseline
        (per_model / f"{rec['name']}.json").write_text(json.dumps(rec, indent=2, default=_json_default))
    table = aggregate(records)
    table.to_csv(out / "aggregate.csv", index=False)
    nested: dict[str, Any] = {}
    for row in table.to_dict(orient="records"):
        nested.setdefault(str(row["method"]), {}).setdefault(str(row["n_controlled"]), {})[str(row["metric"])] = {
            "mean": float(row["mean"]),
            "std": float(row["std"]),
            "n_seeds": int(row["n_seeds"]),
            "values": json.loads(str(row["values"])),
        }
    (out / "aggregate.json").write_text(json.dumps({"config": dataclasses.asdict(cfg), "methods": nested}, indent=2))
    means = mean_results(records, "all")
    save_results(means, out)  # results.json + CSVs of the seed means, readable by load_results / `sb3-psgail plot`
    plot_all(means, out)
    horizons = sorted(
        {m.rsplit("_", 1)[1] for m in table["metric"] if m.startswith("rmse_position_")}, key=lambda h: float(h[:-1])
    )
    parts = []
    for label in ["all", *[str(n) for n in N_CONTROLLED if n != "all"]]:
        if (table["n_controlled"] == label).any():
            parts.append(f"### {label} vehicles controlled\n\n" + markdown_table(table, label, horizons))
    (out / "table.md").write_text("\n\n".join(parts) + "\n")


def main(argv: list[str] | None = None) -> None:
    cfg, given = parse_args(argv)
    print(json.dumps(dataclasses.asdict(cfg)), flush=True)
    run(cfg, given)


if __name__ == "__main__":
    main()
