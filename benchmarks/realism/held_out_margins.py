"""How firmly the committed models meet the long-horizon targets on every held-out recording there is here.

The verdict (``long_horizon_cli.py``) measures each target once, on the validation split: 14 I-80 pairs (one start
each) and 100 sampled windows of five US-101 scenes. The targets are checked again on recordings that are not here,
so a target met by a hair on one split is a coin toss there. This script widens the held-out set and asks how often
each target would hold on recordings like these:

- **I-80, 20 s**: the follower of every validation pair and of every pair the run held out for checkpoint selection,
  controlled from each start ``--every-s`` apart while 20 s remain;
- **US-101, 5 s, every vehicle controlled**: every window of the five validation scenes and of the run's selection
  scenes (the windows of ``us101_collision_events.py``);
- **synthetic long roads, 20 s, 100 agents** (with ``--synthetic-seeds``): the verdict's 2 km road with an on-ramp,
  drawn with generator seeds the verdict does not use (it uses seed 1), ``--synthetic-rollouts`` windows per road,
  each window a unit of the resampling.

Each target is computed as the verdict does (seed means of each algorithm's committed models), then again on
``--bootstrap`` resamples of the recordings (pairs for I-80, scenes for US-101, drawn with replacement; every model
and baseline on the same draw). The share of resamples on which a target holds is its **hold rate**: how often a
set of recordings like these would let it pass. It is a statement about recordings like ours, not a promise.

    python benchmarks/realism/held_out_margins.py --out benchmarks/results/held_out_margins
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import long_horizon_common as lh
from us101_collision_events import DEFAULT_RUN, all_windows, group_scenes

RESULTS = "benchmarks/results/long_horizon_v6_recdisc4/models"
DEFAULT_MODELS = [f"{a}_seed{s}={RESULTS}/{a}_seed{s}.zip" for a in ("psgail", "gail", "rail") for s in (0, 1, 2)]
#: RAIL's published rates at 100 agents, 20 s (``REFERENCE.md`` section 6): collision, offroad, hard brake
PUBLISHED_RAIL = {"collision": 0.031, "offroad": 0.007, "hard_brake": 0.030}
I80_HORIZON, US101_HORIZON, SYNTH_HORIZON, SYNTH_AGENTS = 200, 50, 200, 100


def per_recording(df: pd.DataFrame, horizon: int) -> pd.DataFrame:
    """Sufficient statistics per recording: squared position and speed errors summed at ``horizon`` and their count,
    and the counts of steps colliding, off road, hard braking, with ``|accel| > 3``, of all steps."""
    end = df[df["step"] == horizon]
    err = (
        pd.DataFrame(
            {
                "scene_id": end["scene_id"],
                "pos_sq": (end["x"] - end["logged_x"]) ** 2 + (end["y"] - end["logged_y"]) ** 2,
                "speed_sq": (end["speed"] - end["logged_speed"]) ** 2,
                "n_end": 1,
            }
        )
        .groupby("scene_id")
        .sum()
    )
    rates = (
        pd.DataFrame(
            {
                "scene_id": df["scene_id"],
                "collision": df["is_colliding"].astype(int),
                "offroad": df["is_offroad"].astype(int),
                "hard_brake": df["hard_brake"].astype(int),
                "hard_accel": (df["accel"].abs() > 3.0).astype(int),
                "steps": 1,
            }
        )
        .groupby("scene_id")
        .sum()
    )
    return err.join(rates, how="outer").fillna(0.0)


def metrics(stats: pd.DataFrame, weights: np.ndarray) -> dict[str, float]:
    """Pooled metrics of the recordings taken ``weights`` times each (a bootstrap draw; all ones: the set itself)."""
    w = weights[:, None]
    s = dict(zip(stats.columns, (stats.to_numpy() * w).sum(axis=0), strict=True))
    out = {"rmse_pos": float(np.sqrt(s["pos_sq"] / s["n_end"])), "rmse_speed": float(np.sqrt(s["speed_sq"] / s["n_end"]))}
    out.update({k: float(s[k] / s["steps"]) for k in ("collision", "offroad", "hard_brake", "hard_accel")})
    return out


def targets(m: dict[str, dict[str, dict[str, float]]]) -> dict[str, bool]:
    """The issue's targets on one draw. ``m[road][method]`` holds metrics; an algorithm's value is its seed mean."""

    def mean(road: str, algo: str, key: str) -> float:
        vals = [v[key] for name, v in m[road].items() if name.split("_seed")[0] == algo]
        return float(np.mean(vals))

    i80 = {k: mean("i80", "psgail", k) for k in ("rmse_pos", "rmse_speed", "collision", "offroad")}
    out = {
        "i80: PS-GAIL position RMSE at 20 s <= 25 m": i80["rmse_pos"] <= 25.0,
        "i80: PS-GAIL speed RMSE at 20 s <= 2.0 m/s": i80["rmse_speed"] <= 2.0,
        "i80: PS-GAIL colliding <= 0.005 of steps": i80["collision"] <= 0.005,
        "i80: PS-GAIL off road <= 0.005 of steps": i80["offroad"] <= 0.005,
        "i80: PS-GAIL <= GAIL at 20 s": i80["rmse_pos"] <= mean("i80", "gail", "rmse_pos"),
        "us101: PS-GAIL < constant velocity at 5 s": mean("us101", "psgail", "rmse_pos")
        < m["us101"]["constant_velocity"]["rmse_pos"],
        "us101: PS-GAIL <= GAIL at 5 s": mean("us101", "psgail", "rmse_pos") <= mean("us101", "gail", "rmse_pos"),
        "us101: PS-GAIL |accel| > 3 on < 2 % of steps": mean("us101", "psgail", "hard_accel") < 0.02,
    }
    if "synthetic" in m:
        out["synthetic: PS-GAIL <= GAIL at 20 s"] = mean("synthetic", "psgail", "rmse_pos") <= mean(
            "synthetic", "gail", "rmse_pos"
        )
    for road in ("us101", "synthetic"):
        if road not in m:
            continue
        for rate, published in PUBLISHED_RAIL.items():
            ps = mean(road, "psgail", rate)
            out[f"{road}: PS-GAIL {rate} rate below RAIL's published {published}"] = ps < published
            out[f"{road}: PS-GAIL {rate} rate <= the trained RAIL's"] = ps <= mean(road, "rail", rate)
    return out


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument(
        "--models",
        default=",".join(DEFAULT_MODELS),
        help="NAME=ZIP,... (the algorithm is NAME's first word; only psgail_seedK, gail_seedK, rail_seedK enter the targets)",
    )
    p.add_argument("--run-record", type=Path, default=DEFAULT_RUN, help="a run JSON whose selection files to add")
    p.add_argument(
        "--every-s", type=float, default=5.0, help="seconds between I-80 starts of one pair (0: one start, the verdict's)"
    )
    p.add_argument("--synthetic-seeds", default="", help="generator seeds of synthetic long roads to add, e.g. 2,3,4")
    p.add_argument("--synthetic-rollouts", type=int, default=8, help="windows of 100 agents per synthetic road")
    p.add_argument("--bootstrap", type=int, default=2000, help="resamples of the recordings")
    p.add_argument("--seed", type=int, default=0, help="seed of the resampling")
    lh.add_output_args(p, "margins.json")
    args = p.parse_args(argv)
    if lh.rewrite_table(args, "margins.json", table):
        return
    if args.every_s < 0 or args.bootstrap < 1 or args.synthetic_rollouts < 1:
        p.error(
            f"--every-s must be >= 0, --bootstrap and --synthetic-rollouts >= 1, got {args.every_s}, {args.bootstrap} "
            f"and {args.synthetic_rollouts}"
        )
    synth_seeds = [int(x) for x in args.synthetic_seeds.split(",") if x.strip()]
    if 1 in synth_seeds:
        p.error("--synthetic-seeds: seed 1 is the verdict's road, not a held-out one")

    from sb3_psgail.evaluation import BASELINES, evaluate
    from sb3_psgail.sim.simulator import Simulator

    _, us_scenes = group_scenes(args.run_record)
    us_sim = Simulator([*us_scenes["validation"], *us_scenes["selection"]])
    pair_train, pair_val = lh.load_pairs()
    sel = json.loads(args.run_record.read_text())["selection"]
    sel_pairs = {Path(f).name for part in sel["parts"] for f in part["files"] if "i80" in Path(f).name}
    pairs = [*pair_val, *(s for s in pair_train if Path(s.source).name in sel_pairs)]
    if len(pairs) != len(pair_val) + len(sel_pairs):
        raise ValueError(f"{args.run_record}: selection pairs {sorted(sel_pairs)} are not all among the I-80 pairs")
    i80_sim = Simulator(pairs)
    specs = {
        "i80": lh.i80_instances(i80_sim, I80_HORIZON, args.every_s or None),
        "us101": all_windows(us_sim, US101_HORIZON, lh.PRIME),
    }
    sims, horizons = {"i80": i80_sim, "us101": us_sim}, {"i80": I80_HORIZON, "us101": US101_HORIZON}
    if synth_seeds:
        sims["synthetic"] = Simulator([scene for seed in synth_seeds for scene in lh.load_synthetic(seed)])
        horizons["synthetic"] = SYNTH_HORIZON

    methods: dict[str, tuple[Any, Path | None]] = dict(lh.parse_models(args.models.split(",")))
    methods["constant_velocity"] = (None, None)
    methods["idm_mobil"] = (None, None)

    t0 = time.perf_counter()
    stats: dict[str, dict[str, pd.DataFrame]] = {road: {} for road in sims}
    for name, (cls, path) in methods.items():  # once per model
        model = BASELINES[name]() if cls is None else cls.load(str(path))
        for road in stats:  # once per road
            if road == "synthetic":  # the same sampled windows for every method (one seed); each window is a unit
                df = evaluate(
                    model,
                    None,
                    n_controlled=SYNTH_AGENTS,
                    n_rollouts=args.synthetic_rollouts * len(synth_seeds),
                    horizon=SYNTH_HORIZON,
                    seed=0,
                    simulator=sims[road],
                    method=name,
                )
                df = df.assign(scene_id=df["scene_id"].astype(str) + "#" + df["rollout"].astype(str))
            else:
                df = evaluate(model, None, instances=specs[road], horizon=horizons[road], simulator=sims[road], method=name)
            stats[road][name] = per_recording(df, horizons[road])
        print(name, f"{time.perf_counter() - t0:.0f} s", flush=True)
    recordings = {road: stats[road]["constant_velocity"].index for road in stats}
    for road in stats:  # every model over the same recordings, in the same order
        for name in stats[road]:
            stats[road][name] = stats[road][name].reindex(recordings[road]).fillna(0.0)

    def draw(weights: dict[str, np.ndarray]) -> dict[str, dict[str, dict[str, float]]]:
        return {road: {n: metrics(s, weights[road]) for n, s in stats[road].items()} for road in stats}

    point = draw({road: np.ones(len(recordings[road])) for road in stats})
    point_targets = targets(point)
    rng = np.random.default_rng(args.seed)
    held = dict.fromkeys(point_targets, 0)
    for _ in range(args.bootstrap):  # once per resample
        weights = {
            road: rng.multinomial(len(r), np.full(len(r), 1.0 / len(r))).astype(float) for road, r in recordings.items()
        }
        for name, ok in targets(draw(weights)).items():
            held[name] += int(ok)
    out = {
        "command": " ".join(["python", *sys.argv]),
        "recordings": {road: list(r) for road, r in recordings.items()},
        "rollouts": {road: len(r) if road == "synthetic" else len(specs[road]) for road, r in recordings.items()},
        "synthetic_seeds": synth_seeds,
        "every_s": args.every_s,
        "bootstrap": args.bootstrap,
        "metrics": point,
        "targets": {name: {"met": point_targets[name], "hold_rate": held[name] / args.bootstrap} for name in held},
        "wall_s": time.perf_counter() - t0,
        "provenance": lh.provenance(),
    }
    args.out.mkdir(parents=True, exist_ok=True)
    lh.write_json(args.out / "margins.json", out)
    (args.out / "table.md").write_text(table(out))
    print(table(out))


def table(out: dict[str, Any]) -> str:
    """Markdown: every method's pooled metrics on the held-out recordings, then each target with its hold rate."""
    m = out["metrics"]
    synth = "synthetic" in m
    lines = [
        "| method | I-80 20 s [m] | speed RMSE 20 s | I-80 coll. / off | US-101 5 s [m] | collision | offroad | hard brake "
        "| \\|accel\\| > 3 |" + (" synthetic 20 s [m] | collision | offroad | hard brake |" if synth else ""),
        "|---|---|---|---|---|---|---|---|---|" + ("---|---|---|---|" if synth else ""),
    ]
    for name in m["us101"]:  # once per method
        i, u = m["i80"][name], m["us101"][name]
        row = (
            f"| {name} | {i['rmse_pos']:.1f} | {i['rmse_speed']:.2f} | {i['collision']:.4f} / {i['offroad']:.4f} | "
            f"{u['rmse_pos']:.2f} | {u['collision']:.4f} | {u['offroad']:.4f} | {u['hard_brake']:.4f} | "
            f"{u['hard_accel']:.4f} |"
        )
        if synth:
            y = m["synthetic"][name]
            row += f" {y['rmse_pos']:.1f} | {y['collision']:.4f} | {y['offroad']:.4f} | {y['hard_brake']:.4f} |"
        lines.append(row)
    lines += ["", *family_table(m)]
    lines += [
        "",
        f"| target (seed means) | met on these recordings | hold rate over {out['bootstrap']} resamples |",
        "|---|---|---|",
    ]
    lines += [f"| {name} | {'yes' if t['met'] else 'no'} | {t['hold_rate']:.3f} |" for name, t in out["targets"].items()]
    n = {road: len(r) for road, r in out["recordings"].items()}
    lines.append("")
    lines.append(
        f"Held out: {n['i80']} I-80 pairs ({out['rollouts']['i80']} starts"
        + (f", {out['every_s']:g} s apart), " if out["every_s"] else ", one per pair), ")
        + f"{n['us101']} US-101 scenes ({out['rollouts']['us101']} windows, every vehicle controlled)"
        + (
            f", {n['synthetic']} windows of {SYNTH_AGENTS} agents on synthetic roads of generator seeds "
            f"{', '.join(map(str, out['synthetic_seeds']))}."
            if synth
            else "."
        )
    )
    return "\n".join(lines) + "\n"


def family_table(m: dict[str, dict[str, dict[str, float]]]) -> list[str]:
    """Markdown lines: mean ± std over the seeds of each family of models (the name before ``_seed``)."""
    roads = [r for r in ("us101", "i80", "synthetic") if r in m]
    families: dict[str, list[str]] = {}
    for name in m["us101"]:  # once per method
        families.setdefault(name.rsplit("_seed", 1)[0], []).append(name)
    head = {
        "us101": "US-101 5 s [m] | collision",
        "i80": "I-80 20 s [m] | colliding",
        "synthetic": "synthetic 20 s [m] | collision",
    }
    lines = [
        "| family (mean ± std over seeds) | seeds | " + " | ".join(head[r] for r in roads) + " |",
        "|---|---|" + "---|---|" * len(roads),
    ]
    for fam, names in families.items():  # once per family
        cells = []
        for road in roads:  # once per road
            pos = np.array([m[road][n]["rmse_pos"] for n in names])
            coll = np.array([m[road][n]["collision"] for n in names])
            cells.append(f"{pos.mean():.2f} ± {pos.std():.2f} | {coll.mean():.4f}")
        lines.append(f"| {fam} | {len(names)} | " + " | ".join(cells) + " |")
    return lines


if __name__ == "__main__":
    main()
