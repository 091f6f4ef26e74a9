"""Why do the drivers drift past 5 s, and what fixes it? One fixed budget, 3 seeds, both roads, 20 s evaluation.

Every arm trains PS-GAIL (or RAIL) on the US-101 training scenes plus the I-80 training pairs in one
:class:`~sb3_psgail.envs.DrivingVecEnv` (half of the controlled vehicles on each road), at the same budget, and
evaluates the saved model (see ``long_horizon_common.py`` for the data, the splits and the metrics):

- I-80 validation pairs, 20 s: the follower controlled from 0.5 s after its first frame, its leader replaying the
  log, deterministic actions; position RMSE at 5 / 10 / 20 s, speed RMSE at 20 s, fractions of steps colliding and
  off road, mean signed speed error at 20 s; the same with a start every 10 s while 20 s remain; per-second
  diagnostics (speed bias, gap to the nearest object, lateral drift).
- US-101 validation scenes, every vehicle controlled, 5 s: position RMSE, collision / offroad / hard-brake rates and
  the fraction of steps with |accel| > 3 m/s².

Arms (:data:`ARMS`): ``a_4s`` 4 s episodes; ``b_20s`` episodes of up to 20 s following the data (``min_horizon`` 40);
``c_rail`` b with RAIL penalties (weight 0.3); ``d_bc`` b with a behaviour-cloning warm start; ``e_lambda`` b with
GAE lambda 0.95 instead of 1; ``f_recdisc`` b with a recurrent discriminator (only when the library has one);
``g_synth`` b with the synthetic long road as a fifth of the controlled vehicles and a curriculum 10 -> 100;
``p_synth95`` the same data and curriculum with ``m_gamma95``'s discount and checkpoint selection. The
no-training references are constant velocity, IDM (+ MOBIL on US-101) and the committed US-101-only models of
``benchmarks/results/reproduce_small_v2_full/models``.

Each run writes ``runs/<arm>_seed<k>.json`` (atomically) when it finishes and is skipped when that file exists, so an
interrupted ablation resumes; ``table.md`` and ``table.json`` aggregate whatever runs exist.

Run (from the repository root)::

    python benchmarks/realism/long_horizon_ablation.py --workers 2
    python benchmarks/realism/long_horizon_ablation.py --iterations 2 --arms a_4s,b_20s --seeds 0 --out /tmp/smoke
    python benchmarks/realism/long_horizon_ablation.py --table-only
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import json  # noqa: E402
import multiprocessing as mp  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
import traceback  # noqa: E402
from concurrent.futures import ProcessPoolExecutor, as_completed  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
import long_horizon_common as lh  # noqa: E402

OUT = lh.REPO / "benchmarks" / "results" / "long_horizon_ablation"

#: Settings shared by every arm (the fixed budget): batch 8 000 pairs per iteration
BUDGET: dict[str, Any] = {
    "iterations": 60,
    "n_slots": 200,
    "n_steps": 40,
    "gamma": 0.99,
    "gae_lambda": 1.0,
    "disc_epochs": 10,
    "disc_batch_size": 1000,
    "curriculum": {"start": 10, "increment": 10, "max_agents": 30},
}

ARMS: dict[str, dict[str, Any]] = {
    "a_4s": {"horizon": 40, "min_horizon": 40},
    "b_20s": {"horizon": 200, "min_horizon": 40},
    "c_rail": {"horizon": 200, "min_horizon": 40, "algo": "rail", "penalty_weight": 0.3},
    "d_bc": {"horizon": 200, "min_horizon": 40, "bc_epochs": 5},
    "e_lambda": {"horizon": 200, "min_horizon": 40, "gae_lambda": 0.95},
    "f_recdisc": {"horizon": 200, "min_horizon": 40, "recurrent_discriminator": True},
    # b, starting from the committed US-101-only model of the same algorithm and seed (RAIL from PS-GAIL's)
    "h_warm": {"horizon": 200, "min_horizon": 40, "init_from": "reference"},
    # b trained on US-101 only (the data arm: what adding the I-80 pairs changes at the same budget)
    "l_us101only": {"horizon": 200, "min_horizon": 40, "shares": {"us101": 1.0, "i80": 0.0, "synthetic": 0.0}},
    # b, with the selection scenes held out of training and the checkpoint (every 10 iterations) that scores best
    # on them kept: long_horizon_common.selection_score
    "k_select": {"horizon": 200, "min_horizon": 40, "select_every": 10},
    # k with the paper's first-phase discount (0.95) instead of 0.99
    "m_gamma95": {"horizon": 200, "min_horizon": 40, "select_every": 10, "gamma": 0.95},
    # m with a recurrent discriminator (a GRU over each vehicle's last 10 observation-action pairs)
    "n_recdisc95": {
        "horizon": 200,
        "min_horizon": 40,
        "select_every": 10,
        "gamma": 0.95,
        "recurrent_discriminator": True,
    },
    # m with the collision and offroad fractions of the selection scenes in the selection score (weight 10: a 2 %
    # collision rate weighs as much as 0.2 of an RMSE ratio)
    "o_select_rates": {"horizon": 200, "min_horizon": 40, "select_every": 10, "gamma": 0.95, "select_rates_weight": 10.0},
    # b plus the synthetic long road (a fifth of the controlled vehicles), the curriculum growing to 100 agents there
    "g_synth": {
        "horizon": 200,
        "min_horizon": 40,
        "shares": {"us101": 0.4, "i80": 0.4, "synthetic": 0.2},
        "curriculum": {"start": 10, "increment": 30, "max_agents": 100},
    },
    # m with GAE lambda 0.95 (e_lambda's change, which had the lowest US-101 rates of the first round, on m)
    "q_lambda95": {"horizon": 200, "min_horizon": 40, "select_every": 10, "gamma": 0.95, "gae_lambda": 0.95},
    # m trained twice as long, still keeping the best of its checkpoints
    "r_long120": {"horizon": 200, "min_horizon": 40, "select_every": 10, "gamma": 0.95, "iterations": 120},
}
# g's synthetic long road and curriculum to 100 agents with m's discount and keep-best: does living among many learned
# drivers on a long road lower the rates with 100 agents there, and at what cost on the real roads?
ARMS["p_synth95"] = {**ARMS["g_synth"], "select_every": 10, "gamma": 0.95}
# n's recurrent discriminator over the last 4 observation-action pairs instead of 10 (cheaper, closer to m's critic)
ARMS["t_recdisc4"] = {**ARMS["n_recdisc95"], "discriminator_sequence_length": 4}
# t trained twice as long (its selection scores were still falling at 60 iterations)
ARMS["u_recdisc4_120"] = {**ARMS["t_recdisc4"], "iterations": 120}
# p and q together: the synthetic long road with GAE lambda 0.95
ARMS["s_synth_lambda95"] = {**ARMS["p_synth95"], "gae_lambda": 0.95}
# t with q's GAE lambda 0.95 (q lowered m's US-101 error; t lowered its rates): do the two gains add up?
ARMS["v_recdisc4_lambda95"] = {**ARMS["t_recdisc4"], "gae_lambda": 0.95}
# v over 2 steps instead of 4: the shortest history, the closest to the single-pair critic's US-101 error
ARMS["w_recdisc2_lambda95"] = {**ARMS["v_recdisc4_lambda95"], "discriminator_sequence_length": 2}
# v with the window's pairs side by side in the MLP instead of a GRU over them (window_encoder="flat"): the
# discriminator then trains on the hand-written gradient path, 3.6x less CPU per train call at 4 pairs
ARMS["x_flat4_lambda95"] = {**ARMS["v_recdisc4_lambda95"], "discriminator_kwargs": {"window_encoder": "flat"}}
# v with every vehicle of a window controlled from the first iteration (no curriculum; v reaches all of them only in its
# last 20 iterations): the US-101 collisions are two learned neighbours drifting into each other
ARMS["y_allagents_recdisc4"] = {**ARMS["v_recdisc4_lambda95"], "curriculum": {"start": 30, "increment": 10, "max_agents": 30}}
# v keeping the checkpoint by RMSE plus 50 x the selection scenes' collision and offroad fractions (o_select_rates
# weighed them 10x and never changed a pick): the same training per seed, another checkpoint kept where it collides less
ARMS["z_select_rates50"] = {**ARMS["v_recdisc4_lambda95"], "select_rates_weight": 50.0}
# v with the synthetic long road as a fifth of the controlled vehicles and the curriculum to 100 agents there (p's data
# on v): the synthetic roads have standing queues (a tenth of their steps below 0.5 m/s) that the real data barely
# has, and v's drivers creep into stopped leaders on synthetic roads they never saw
ARMS["aa_synth_recdisc4"] = {
    **ARMS["v_recdisc4_lambda95"],
    "shares": ARMS["p_synth95"]["shares"],
    "curriculum": ARMS["p_synth95"]["curriculum"],
}
# v trained on every scene and its mirror image: one seed drifted left on straight roads, and US-101's scenes curve left
# on average (so its drivers turn left more than right); other seeds turned out to drift either way
ARMS["ab_mirror_recdisc4"] = {**ARMS["v_recdisc4_lambda95"], "mirror": True}
# v's runs (the same training per seed) keeping the checkpoint by RMSE plus 10 x the collision and offroad fractions on
# a synthetic road with an on-ramp that v never trains on: most of v's collisions on unseen synthetic roads are at the
# merge, where the selection scenes of US-101 and I-80 hold little
ARMS["ac_select_synth10"] = {**ARMS["v_recdisc4_lambda95"], "select_synthetic_weight": 10.0}
REFERENCE_MODELS = lh.REPO / "benchmarks" / "results" / "reproduce_small_v2_full" / "models"


def recurrent_discriminator_kwargs(length: int = 10) -> dict[str, Any] | None:
    """The library's sequence-discriminator option over ``length`` steps, when it has one (None otherwise)."""
    import inspect

    from sb3_psgail.adversarial.trainer import AdversarialTrainer

    params = inspect.signature(AdversarialTrainer.__init__).parameters
    for name in ("discriminator_sequence_length", "recurrent_discriminator", "discriminator_recurrent"):
        if name in params:
            return {name: length if "length" in name else True}
    return None


def make_env_and_demos(settings: dict[str, Any], seed: int) -> tuple[Any, list[Any], dict[str, Any]]:
    """The training env over both roads and the expert tracks, with a record of what they hold."""
    from sb3_psgail.envs import DrivingVecEnv
    from sb3_psgail.sim.simulator import Simulator

    ts = lh.training_set(
        settings.get("shares", lh.DEFAULT_SHARES),
        hold_out_selection=bool(settings.get("select_every")),
        mirror=bool(settings.get("mirror")),
    )
    sim = Simulator(ts.scenes)
    env = DrivingVecEnv(
        ts.scenes,
        n_slots=settings["n_slots"],
        agents_per_scene=1,
        horizon=settings["horizon"],
        min_horizon=settings["min_horizon"],
        prime_steps=lh.PRIME,
        seed=seed,
        controllable=ts.masks,
        scene_weights=ts.weights,
        simulator=sim,
    )
    demos, counts = lh.demonstrations(ts, sim, seed)
    roads = sorted(set(ts.road))
    horizons = env.horizons_for(1)
    info = {
        "scenes_per_road": {r: ts.road.count(r) for r in roads},
        "expert_pairs_per_road": counts,
        "horizon_steps_per_road_1_agent": {
            r: [int(h) for h, rr in zip(horizons, ts.road, strict=True) if rr == r] for r in roads
        },
        "max_agents_per_scene": env.max_agents_per_scene,
    }
    return env, demos, info


def train_run(settings: dict[str, Any], name: str, seed: int, out: str) -> dict[str, Any]:
    """Train one arm for one seed, save the model, evaluate the saved zip and write the run's JSON (worker)."""
    import torch as th
    from stable_baselines3.common.logger import configure

    th.set_num_threads(1)
    t0 = time.perf_counter()
    algo = settings.get("algo", "psgail")
    env, demos, data_info = make_env_and_demos(settings, seed)
    cls = lh.algo_class(algo)
    kwargs: dict[str, Any] = {
        "n_steps": settings["n_steps"],
        "gamma": settings["gamma"],
        "gae_lambda": settings["gae_lambda"],
        "batch_size": 1000,
        lh.trainer_kwargs_name(): {"n_epochs": settings["disc_epochs"], "batch_size": settings["disc_batch_size"]},
        "seed": seed,
        "device": "cpu",
        "verbose": 0,
        "bc_epochs": settings.get("bc_epochs", 0),
    }
    curriculum = None
    if algo in ("psgail", "rail"):
        cur = dict(settings["curriculum"])
        top = min(cur["max_agents"], env.max_agents_per_scene)
        cur["start"] = min(cur["start"], top)  # a start at the top: every vehicle controlled from the first iteration
        stages = len(range(cur["start"], top + 1, cur["increment"])) or 1
        curriculum = {**cur, "max_agents": top, "every_n_iterations": max(1, settings["iterations"] // stages)}
        kwargs["curriculum"] = curriculum
        env.set_agents_per_scene(curriculum["start"])
    if algo == "rail":
        kwargs["penalty_weight"] = settings["penalty_weight"]
    if settings.get("recurrent_discriminator"):
        extra = recurrent_discriminator_kwargs(int(settings.get("discriminator_sequence_length", 10)))
        if extra is None:
            raise RuntimeError("this library has no recurrent discriminator option")
        kwargs.update(extra)
    if settings.get("discriminator_kwargs"):
        kwargs["discriminator_kwargs"] = dict(settings["discriminator_kwargs"])
    model = cls("MlpGruPolicy", env, demos, **kwargs)
    init_from = None
    if settings.get("init_from") == "reference":
        init_from = warm_start(model, algo, seed)
    log_dir = Path(out) / "train_logs" / f"{name}_seed{seed}"
    model.set_logger(configure(str(log_dir), ["csv"]))
    setup_s = time.perf_counter() - t0
    t1 = time.perf_counter()
    path = Path(out) / "models" / f"{name}_seed{seed}.zip"
    path.parent.mkdir(parents=True, exist_ok=True)
    batch = settings["n_slots"] * settings["n_steps"]
    every = settings.get("select_every")
    selection: list[dict[str, Any]] = []
    select_s = 0.0
    if not every:
        model.learn(settings["iterations"] * batch)
        model.save(path)
    else:  # train in chunks; keep the checkpoint that scores best on the held-out selection scenes
        best = float("inf")
        # after every chunk the whole training state is saved, so a run stopped between chunks resumes there
        resume = Path(out) / "resume" / f"{name}_seed{seed}"
        done_s = 0.0
        if (resume / "progress.json").exists():
            from sb3_psgail.adversarial.checkpoint import load_checkpoint

            progress = json.loads((resume / "progress.json").read_text())
            model = load_checkpoint(resume / "checkpoint", env, demos, cls=cls, device="cpu")
            model.set_logger(configure(str(log_dir), ["csv"]))
            selection, best = progress["selection"], progress["best"]
            select_s, done_s = progress["selection_s"], progress["train_and_selection_s"]
            print(f"{name} seed {seed}: resumed at iteration {model.n_iterations}", flush=True)
        while model.n_iterations < settings["iterations"]:
            chunk = min(every, settings["iterations"] - model.n_iterations)
            model.learn(chunk * batch, reset_num_timesteps=model.n_iterations == 0)
            t2 = time.perf_counter()
            score = {
                "iteration": int(model.n_iterations),
                **lh.selection_score(
                    model,
                    rates_weight=float(settings.get("select_rates_weight", 0.0)),
                    synthetic_weight=float(settings.get("select_synthetic_weight", 0.0)),
                ),
            }
            select_s += time.perf_counter() - t2
            score["kept"] = score["score"] < best
            if score["kept"]:
                best = score["score"]
                model.save(path)
            selection.append(score)
            print(f"{name} seed {seed}: it {model.n_iterations} selection {score}", flush=True)
            if model.n_iterations < settings["iterations"]:
                from sb3_psgail.adversarial.checkpoint import save_checkpoint

                save_checkpoint(model, resume / "checkpoint")
                progress = {
                    "selection": selection,
                    "best": best,
                    "selection_s": select_s,
                    "train_and_selection_s": done_s + time.perf_counter() - t1,
                }
                lh.write_json(resume / "progress.json", progress)
        t1 -= done_s
    train_s = time.perf_counter() - t1 - select_s
    env.close()
    loaded = cls.load(path, device="cpu")  # the saved zip, as a user would load it
    evaluation = lh.evaluate_all(loaded, f"{name}_seed{seed}", with_synthetic=bool(settings.get("eval_synthetic")))
    rec = {
        "name": f"{name}_seed{seed}",
        "arm": name,
        "seed": seed,
        "algo": algo,
        "settings": settings,
        "curriculum": curriculum,
        "init_from": init_from,
        "selection": selection,
        "selection_s": select_s,
        "data": data_info,
        "n_iterations": int(model.n_iterations),
        "setup_s": setup_s,
        "train_s": train_s,
        "s_per_iteration": train_s / max(settings["iterations"], 1),
        "curves": read_curves(log_dir / "progress.csv"),
        "evaluation": evaluation,
        "provenance": lh.provenance(),
    }
    lh.write_json(Path(out) / "runs" / f"{name}_seed{seed}.json", rec)
    return rec


def warm_start(model: Any, algo: str, seed: int) -> str:
    """Copy the policy and discriminator weights of the committed US-101-only model of this algorithm and seed.

    Only the weights move: every setting of the new run (horizon, data, discriminator trainer, curriculum) stays the
    arm's own, and the optimisers and reward normaliser start fresh. RAIL, which has no committed model, starts from
    PS-GAIL's (the same networks).
    """
    source = REFERENCE_MODELS / f"{'psgail' if algo == 'rail' else algo}_seed{seed}.zip"
    from sb3_psgail.adversarial.checkpoint import copy_weights

    copy_weights(lh.algo_class("psgail" if algo == "rail" else algo).load(source, device="cpu"), model)
    return str(source.relative_to(lh.REPO))


def read_curves(path: Path) -> dict[str, Any]:
    import pandas as pd

    if not path.is_file() or path.stat().st_size == 0:
        return {}
    df = pd.read_csv(path)
    out: dict[str, Any] = {"rows": len(df)}
    for key in df.columns:
        if key.startswith(("critic/", "disc/", "diag/", "curriculum/", "rollout/ep_rew")) and df[key].notna().any():
            col = df[key].dropna()
            out[key] = {"first": float(col.iloc[0]), "last": float(col.iloc[-1])}
    return out


def evaluate_reference(name: str, out: str) -> dict[str, Any]:
    """A baseline driver or a committed US-101-only model, evaluated like the arms (worker)."""
    import torch as th

    th.set_num_threads(1)
    from sb3_psgail.evaluation import BASELINES

    if name in ("constant_velocity", "idm_mobil"):
        method: Any = BASELINES[name]()
    else:  # "<algo>_seed<k>" of the committed reproduction
        method = lh.algo_class(name.split("_seed")[0]).load(REFERENCE_MODELS / f"{name}.zip", device="cpu")
    rec = {
        "name": f"ref_{name}",
        "arm": f"ref_{name.split('_seed')[0]}" if "_seed" in name else name,
        "seed": int(name.split("_seed")[1]) if "_seed" in name else None,
        "evaluation": lh.evaluate_all(method, name),
        "provenance": lh.provenance(),
    }
    lh.write_json(Path(out) / "runs" / f"ref_{name}.json", rec)
    return rec


# ----------------------------------------------------------------------------------------------------------------------
# the table
COLUMNS: tuple[tuple[str, str, str, str], ...] = (
    ("i80_20s", "rmse_pos_5s", "I-80 pos 5 s [m]", "{:.1f}"),
    ("i80_20s", "rmse_pos_10s", "10 s", "{:.1f}"),
    ("i80_20s", "rmse_pos_20s", "20 s", "{:.1f}"),
    ("i80_20s", "rmse_speed_20s", "speed RMSE 20 s [m/s]", "{:.2f}"),
    ("i80_20s", "collision_frac", "colliding", "{:.3f}"),
    ("i80_20s", "offroad_frac", "off road", "{:.3f}"),
    ("i80_20s", "speed_bias_end", "speed bias 20 s [m/s]", "{:+.2f}"),
    ("i80_20s_every10s", "rmse_pos_20s", "pos 20 s, starts every 10 s", "{:.1f}"),
    ("us101_5s_all", "rmse_pos_5s", "US-101 pos 5 s [m]", "{:.2f}"),
    ("us101_5s_all", "collision_rate", "collision", "{:.3f}"),
    ("us101_5s_all", "offroad_rate", "offroad", "{:.3f}"),
    ("us101_5s_all", "hard_brake_rate", "hard brake", "{:.3f}"),
    ("us101_5s_all", "hard_accel_frac", "\\|accel\\| > 3", "{:.3f}"),
    ("synthetic_20s_100agents", "rmse_pos_20s", "synthetic 100 agents pos 20 s [m]", "{:.1f}"),
    ("synthetic_20s_100agents", "collision_rate", "collision", "{:.3f}"),
    ("synthetic_20s_100agents", "offroad_rate", "offroad", "{:.3f}"),
)


def aggregate(out: Path) -> tuple[str, dict[str, Any]]:
    """Mean ± std over seeds of every arm and reference that has runs."""
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    by_arm: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        by_arm.setdefault(r["arm"], []).append(r)
    order = [*ARMS, "ref_psgail", "ref_gail", "constant_velocity", "idm_mobil"]
    arms = [a for a in order if a in by_arm] + [a for a in by_arm if a not in order]
    table: dict[str, Any] = {}
    head = "| arm | seeds | " + " | ".join(c[2] for c in COLUMNS) + " | train s |"
    lines = [head, "|---" * (len(COLUMNS) + 3) + "|"]
    for arm in arms:
        rs = by_arm[arm]
        row: dict[str, Any] = {"seeds": [r["seed"] for r in rs]}
        cells = []
        for part, key, _, fmt in COLUMNS:
            if not all(part in r["evaluation"] for r in rs):  # evaluated without the synthetic road
                cells.append("–")
                continue
            vals = np.array([r["evaluation"][part][key] for r in rs], dtype=float)
            row[f"{part}/{key}"] = {"mean": float(vals.mean()), "std": float(vals.std(ddof=1)) if len(vals) > 1 else 0.0,
                                    "values": vals.tolist()}  # fmt: skip
            cell = fmt.format(vals.mean())
            if len(vals) > 1:
                cell += " ± " + fmt.format(vals.std(ddof=1)).lstrip("+")
            cells.append(cell)
        train = [r.get("train_s") for r in rs if r.get("train_s") is not None]
        table[arm] = row
        seeds = ",".join(str(s) for s in row["seeds"] if s is not None) or "–"
        lines.append(f"| {arm} | {seeds} | " + " | ".join(cells) + f" | {np.mean(train):.0f} |" if train else
                     f"| {arm} | {seeds} | " + " | ".join(cells) + " | – |")  # fmt: skip
    text = "\n".join(lines) + "\n"
    trained = [a for a in arms if a in ARMS]
    if trained:
        key = "i80_20s/rmse_pos_20s"
        best = min(trained, key=lambda a: table[a][key]["mean"])
        worst = max(trained, key=lambda a: table[a][key]["mean"])
        for label, arm in (("best", best), ("worst", worst)):
            text += "\n" + diagnostics_table(by_arm[arm], f"{label} arm by I-80 position RMSE at 20 s: {arm}")
            table[arm]["diagnostics_mean_over_seeds"] = mean_diagnostics(by_arm[arm])
    return text, table


DIAG_KEYS = ("speed_bias", "speed_rmse", "gap_median", "gap_median_log", "lateral_rmse", "colliding", "offroad")


def mean_diagnostics(runs: list[dict[str, Any]]) -> dict[str, list[float]]:
    """The per-second I-80 diagnostics averaged over the seeds."""
    diags = [r["evaluation"]["i80_20s_diagnostics"] for r in runs]
    out = {"t_s": diags[0]["t_s"]}
    for k in DIAG_KEYS:
        out[k] = np.mean([d[k] for d in diags], axis=0).tolist()
    return out


def diagnostics_table(runs: list[dict[str, Any]], title: str) -> str:
    """Markdown: the I-80 validation diagnostics over the rollout's time (every 2 s), mean over seeds."""
    d = mean_diagnostics(runs)
    lines = [
        f"### {title} (I-80 validation pairs, mean over {len(runs)} seeds)",
        "",
        "| t [s] | speed bias [m/s] | speed RMSE [m/s] | gap to nearest object, model / log [m] | lateral RMSE [m] "
        "| colliding | off road |",
        "|---|---|---|---|---|---|---|",
    ]
    for i, t in enumerate(d["t_s"]):
        if round(t) % 2:
            continue
        lines.append(
            f"| {t:g} | {d['speed_bias'][i]:+.2f} | {d['speed_rmse'][i]:.2f} | {d['gap_median'][i]:.1f} / "
            f"{d['gap_median_log'][i]:.1f} | {d['lateral_rmse'][i]:.2f} | {d['colliding'][i]:.3f} | {d['offroad'][i]:.3f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arms", default=",".join(a for a in ARMS if a not in ("f_recdisc", "g_synth")))
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--iterations", type=int, default=None, help="every arm's iterations (default: the arm's own, else 60)")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(OUT))
    p.add_argument("--no-references", action="store_true", help="skip the baselines and the committed models")
    p.add_argument("--table-only", action="store_true")
    p.add_argument(
        "--eval-synthetic",
        action="store_true",
        help="also evaluate every trained arm on the synthetic long road (100 agents, 20 s)",
    )
    ns = p.parse_args(argv)
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    if not ns.table_only:
        seeds = [int(s) for s in ns.seeds.split(",") if s]
        tasks: list[tuple[Any, tuple[Any, ...], str]] = []
        refs = (
            []
            if ns.no_references
            else ["constant_velocity", "idm_mobil"] + [f"{a}_seed{k}" for a in ("psgail", "gail") for k in seeds]
        )
        for ref in refs:
            tasks.append((evaluate_reference, (ref, str(out)), f"ref_{ref}"))
        # seed-major order: the first seeds of every arm finish first, so a cut-short ablation has all arms
        for seed in seeds:
            for arm in ns.arms.split(","):
                settings = {**BUDGET, **ARMS[arm]}
                if ns.iterations is not None:
                    settings["iterations"] = ns.iterations
                if ns.eval_synthetic:
                    settings["eval_synthetic"] = True
                tasks.append((train_run, (settings, arm, seed, str(out)), f"{arm}_seed{seed}"))
        pending = [t for t in tasks if not (out / "runs" / f"{t[2]}.json").exists()]
        print(f"{len(tasks) - len(pending)} runs kept, {len(pending)} to do", flush=True)
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=ns.workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(fn, *args): label for fn, args, label in pending}
            for fut in as_completed(futures):
                label = futures[fut]
                try:
                    fut.result()
                    print(f"[{time.perf_counter() - t0:6.0f} s] done {label}", flush=True)
                except Exception:  # one failed run must not lose the others
                    print(f"[{time.perf_counter() - t0:6.0f} s] FAILED {label}\n{traceback.format_exc()}", flush=True)
    text, table = aggregate(out)
    (out / "table.md").write_text(text)
    lh.write_json(out / "table.json", {"budget": BUDGET, "arms": ARMS, "table": table, "provenance": lh.provenance()})
    print(text)


if __name__ == "__main__":
    main()
