"""Where and when do the drivers collide and leave the road on the synthetic long road with 100 agents (or more)?

The long-horizon benchmark's synthetic evaluation (generator seed 1, 2 km, 100 controlled of the vehicles present,
the others replaying the generated log, 20 s, 4 rollouts, seed 0), split by second of the rollout, by position along
the road, by the controlled vehicle's lane offset, and against the same vehicles in the log (``logged_*`` columns);
with ``--seeds`` and ``--rollouts``, on other roads of the same generator. Each collision onset (a vehicle's first
colliding step in a window) is classified as in ``us101_collision_events.py`` (into its own leader, or not; lane
changes), and the onsets into the leader are described by the speed, the acceleration one step before and whether
the leader changed in the 2 s before (a gap jump of more than :data:`LEADER_CHANGE_JUMP`); and what a vehicle does
next when it is slow and close behind its leader, against the log (:func:`queue_behaviour`); and the collision rates
inside and outside the merge zone (:func:`merge_zone`). With ``--no-ramp`` the same roads are drawn without their
on-ramp: no merge and no standing queue; with ``--agents all`` every vehicle present over a window is controlled
(none of them replays its log).

Run (repository root)::

    OMP_NUM_THREADS=1 python benchmarks/realism/synthetic_collisions.py \
        --models psgail=benchmarks/results/long_horizon_v4/models/psgail_seed0.zip --out /tmp/synthetic_collisions.json
    # the roads the verdict never drives
    OMP_NUM_THREADS=1 python benchmarks/realism/synthetic_collisions.py --seeds 2,3,4 --rollouts 24 --models ... --out F
    # and without their on-ramp
    OMP_NUM_THREADS=1 python benchmarks/realism/synthetic_collisions.py --seeds 2,3,4 --no-ramp --rollouts 24 --models ... \
        --out F
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import long_horizon_common as lh
from us101_collision_events import onset_kinds, onset_rows

#: a change of the gap to the leader by more than this within 2 s is a new leader (a cut-in or a lane change). Units: m
LEADER_CHANGE_JUMP = 8.0
#: the merge zone of the synthetic roads starts this far before the on-ramp's first merge point and ends at the ramp's
#: end: the main-lane vehicles there slow for (replayed) ramp vehicles that merge at short gaps. Units: m
MERGE_APPROACH = 100.0


def merge_zone(
    df: Any, ramp_start: float = lh.SYNTH["ramp_start"], ramp_end: float = lh.SYNTH["ramp_end"]
) -> dict[str, float]:
    """Collision rates inside the merge zone (``ramp_start - MERGE_APPROACH`` to ``ramp_end`` along the road, by the
    vehicle's x) and outside it, and the share of all colliding steps that lie inside."""
    col = df["is_colliding"].to_numpy(bool)
    x = df["x"].to_numpy()
    inside = (x >= ramp_start - MERGE_APPROACH) & (x < ramp_end)
    return {
        "from_m": ramp_start - MERGE_APPROACH,
        "to_m": ramp_end,
        "share_of_steps": float(inside.mean()),
        "collision_rate_inside": float(col[inside].mean()) if inside.any() else float("nan"),
        "collision_rate_outside": float(col[~inside].mean()) if (~inside).any() else float("nan"),
        "share_of_colliding_steps_inside": float(col[inside].sum() / col.sum()) if col.any() else float("nan"),
    }


def breakdown(df: Any) -> dict[str, Any]:
    """Rates per second, per 250 m of road and in the log, of one evaluation's rows."""
    col = df["is_colliding"].to_numpy(bool)
    off = df["is_offroad"].to_numpy(bool)
    t = np.ceil(df["time_s"].to_numpy() - 1e-9).astype(int)
    x = df["x"].to_numpy()
    out: dict[str, Any] = {
        "collision_rate": float(col.mean()),
        "offroad_rate": float(off.mean()),
        "logged_collision_rate": float(df["logged_is_colliding"].to_numpy(bool).mean()),
        "logged_offroad_rate": float(df["logged_is_offroad"].to_numpy(bool).mean()),
        "colliding_also_in_log": float((col & df["logged_is_colliding"].to_numpy(bool)).sum() / max(col.sum(), 1)),
        "per_second": {
            "t_s": sorted(set(t.tolist())),
            "collision": [float(col[t == s].mean()) for s in sorted(set(t.tolist()))],
            "offroad": [float(off[t == s].mean()) for s in sorted(set(t.tolist()))],
        },
    }
    edges = np.arange(np.floor(x.min() / 250) * 250, x.max() + 250, 250)
    b = np.digitize(x, edges)
    out["per_250m"] = {
        "x_from_m": [float(edges[i - 1]) for i in sorted(set(b.tolist()))],
        "steps": [int((b == i).sum()) for i in sorted(set(b.tolist()))],
        "collision": [float(col[b == i].mean()) for i in sorted(set(b.tolist()))],
        "offroad": [float(off[b == i].mean()) for i in sorted(set(b.tolist()))],
    }
    out["merge_zone"] = merge_zone(df)
    dist = df["distance_to_nearest_object"].to_numpy()
    out["speed_of_colliding_mean"] = float(df["speed"].to_numpy()[col].mean()) if col.any() else None
    out["logged_speed_of_colliding_mean"] = float(df["logged_speed"].to_numpy()[col].mean()) if col.any() else None
    out["nearest_object_median_m"] = float(np.median(dist))
    kinds = onset_kinds(df)
    out["onsets"] = {k: v for k, v in kinds.items() if not isinstance(v, list)}
    out["onsets"]["median_step"] = float(np.median(kinds["steps"])) if kinds["steps"] else None
    first = onset_rows(df, gap_20=("gap_to_leader", 20), accel_1=("accel", 1), speed_1=("speed", 1))
    into = first[first["into_leader"]]
    out["into_leader"] = {
        "onsets": len(into),
        "median_speed_mps": float(into["speed_1"].median()) if len(into) else None,
        "median_accel_before_mps2": float(into["accel_1"].median()) if len(into) else None,
        "median_gap_2s_before_m": float(into["gap_20"].median()) if len(into) else None,
        "share_new_leader_in_2s": float(((into["gap_20"] - into["prev_gap"]).abs() > LEADER_CHANGE_JUMP).mean())
        if len(into)
        else None,
    }
    colliding_steps = df[df["is_colliding"]].groupby(["rollout", "vehicle_id"]).size()
    out["mean_colliding_steps_per_colliding_vehicle"] = float(colliding_steps.mean()) if len(colliding_steps) else None
    out["accel_quantiles_0.001_0.01"] = [float(q) for q in df["accel"].quantile([0.001, 0.01])]
    out["logged_accel_quantiles_0.001_0.01"] = [float(q) for q in df["logged_accel"].quantile([0.001, 0.01])]
    out["min_accel"] = float(df["accel"].min())
    out["logged_speed_shares"] = speed_shares(df)
    out["in_queue"] = queue_behaviour(df)
    out["rolling_back_share"] = float((df["speed"] < 0).mean())
    out["logged_rolling_back_share"] = float((df["logged_speed"] < 0).mean())
    return out


#: speed bands of :func:`queue_behaviour`. Units: m/s
QUEUE_SPEED_BANDS = ((-np.inf, 0.0), (0.0, 0.5), (0.5, 2.0), (2.0, 5.0))
#: a vehicle this close behind its leader is in a queue. Units: m
QUEUE_GAP = 5.0


def queue_behaviour(df: Any) -> dict[str, dict[str, float | int]]:
    """What a vehicle does next when it is slow and less than :data:`QUEUE_GAP` behind its leader, per speed band, for
    the simulation (not yet colliding) and for the log on the same windows: the steps, the mean acceleration of the
    next step, and the share of next steps accelerating by more than 0.3 m/s²."""
    rows = df.sort_values(["rollout", "vehicle_id", "step"])
    per_vehicle = rows.groupby(["rollout", "vehicle_id"])
    nxt, log_nxt = per_vehicle["accel"].shift(-1), per_vehicle["logged_accel"].shift(-1)
    out: dict[str, dict[str, float | int]] = {}
    for lo, hi in QUEUE_SPEED_BANDS:  # once per speed band
        sim = rows["speed"].between(lo, hi, inclusive="left") & (rows["gap_to_leader"] < QUEUE_GAP) & ~rows["is_colliding"]
        log = rows["logged_speed"].between(lo, hi, inclusive="left") & (rows["logged_gap_to_leader"] < QUEUE_GAP)
        a, b = nxt[sim].dropna(), log_nxt[log].dropna()
        out["below 0" if lo == -np.inf else f"{lo:g}-{hi:g}"] = {
            "steps": len(a),
            "next_accel_mean": float(a.mean()) if len(a) else float("nan"),
            "share_accelerating": float((a > 0.3).mean()) if len(a) else float("nan"),
            "logged_steps": len(b),
            "logged_next_accel_mean": float(b.mean()) if len(b) else float("nan"),
            "logged_share_accelerating": float((b > 0.3).mean()) if len(b) else float("nan"),
        }
    return out


def speed_shares(df: Any) -> dict[str, float]:
    """Shares of the controlled vehicles' logged steps below 0.5, 2 and 5 m/s, and the median logged gap to the leader
    below 2 m/s: how much standing and creeping traffic the recording holds."""
    v = df["logged_speed"].to_numpy()
    slow = v < 2.0
    return {
        "below_0.5": float(np.mean(v < 0.5)),
        "below_2": float(np.mean(slow)),
        "below_5": float(np.mean(v < 5.0)),
        "median_gap_below_2_m": float(np.nanmedian(df["logged_gap_to_leader"].to_numpy()[slow])) if slow.any() else None,
    }


def real_speed_shares() -> dict[str, dict[str, float | None]]:
    """:func:`speed_shares` of the real recordings, replayed: every I-80 pair (the follower, from 0.5 s after its first
    frame and every 10 s after) and 100 sampled 5 s windows of the 21 US-101 scenes, every vehicle."""
    from sb3_psgail.evaluation import BASELINES, evaluate
    from sb3_psgail.sim.simulator import Simulator

    log = BASELINES["logged_replay"]()
    pairs = Simulator([scene for part in lh.load_pairs() for scene in part])
    us = Simulator([scene for part in lh.load_us101() for scene in part])
    df_pairs = evaluate(log, None, instances=lh.i80_instances(pairs, 200, 10.0), horizon=200, simulator=pairs)
    df_us = evaluate(log, None, n_controlled="all", n_rollouts=100, horizon=50, seed=0, simulator=us)
    return {"i80_pairs": speed_shares(df_pairs), "us101": speed_shares(df_us)}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", default="", help="comma-separated name=model.zip (constant velocity and IDM always run)")
    p.add_argument("--seeds", default="", help="generator seeds of the roads (default: the verdict's road, seed 1)")
    p.add_argument("--rollouts", type=int, default=4, help="windows of --agents agents, over all the roads")
    p.add_argument(
        "--agents", default="100", help="controlled vehicles per window, or 'all' (every vehicle present throughout)"
    )
    p.add_argument("--no-ramp", action="store_true", help="the same roads without their on-ramp (no merge, no standing queue)")
    p.add_argument("--real-speed-shares", action="store_true", help="also the real recordings' slow-traffic shares")
    p.add_argument("--out", required=True)
    args = p.parse_args()
    if args.rollouts < 1:
        p.error(f"--rollouts must be >= 1, got {args.rollouts}")
    if args.agents != "all" and not (args.agents.isdigit() and int(args.agents) >= 1):
        p.error(f"--agents must be a whole number >= 1 or 'all', got {args.agents!r}")
    agents: int | str = args.agents if args.agents == "all" else int(args.agents)

    import torch as th

    from sb3_psgail.adversarial.checkpoint import load_model
    from sb3_psgail.evaluation import BASELINES, evaluate

    from sb3_psgail.sim.simulator import Simulator

    th.set_num_threads(1)
    seeds = [int(k) for k in args.seeds.split(",") if k.strip()]
    if args.no_ramp and not seeds:
        p.error("--no-ramp needs --seeds (the verdict's road keeps its ramp)")
    extra = {"on_ramp": False} if args.no_ramp else {}
    road = Simulator([s for k in seeds for s in lh.load_synthetic(k, **extra)]) if seeds else lh.validation(True).synthetic
    methods: dict[str, Any] = {"constant_velocity": BASELINES["constant_velocity"](), "idm_mobil": BASELINES["idm_mobil"]()}
    for item in [v for v in args.models.split(",") if v]:
        name, _, path = item.partition("=")
        methods[name] = load_model(path, device="cpu")  # the class the zip records
    result: dict[str, Any] = {
        "command": " ".join(sys.argv),
        "seeds": seeds or [1],
        "rollouts": args.rollouts,
        "agents": agents,
        "on_ramp": not args.no_ramp,
        "provenance": lh.provenance(),
        "results": {},
    }
    if args.real_speed_shares:
        result["real_logged_speed_shares"] = real_speed_shares()
        print("real recordings", result["real_logged_speed_shares"], flush=True)
    for name, m in methods.items():
        df = evaluate(m, None, n_controlled=agents, n_rollouts=args.rollouts, horizon=200, seed=0, simulator=road, method=name)
        r = breakdown(df)
        result["results"][name] = r
        print(name, {k: v for k, v in r.items() if isinstance(v, float)}, flush=True)
    lh.write_json(Path(args.out), result)


if __name__ == "__main__":
    main()
