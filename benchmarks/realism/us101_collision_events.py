"""How often, and in how many distinct events, committed models collide on US-101 at 5 s with every vehicle controlled.

The verdict's US-101 protocol samples 100 of the 116 qualifying windows of the five validation scenes, each once,
and consecutive windows start 0.1 s apart: one pair of vehicles drifting into each other in one
stretch of one recording shows up in several windows. The collision rate of a model is then a count of a few events,
weighted by how many windows happen to reproduce each. This script counts those events and widens the set of
scenes, so that two models' collision rates can be compared with the number of events behind them in view:

- ``validation``: the five validation scenes (the verdict's);
- ``selection``: the US-101 scenes the run held out for checkpoint selection (never trained on; chosen by RMSE only);
- ``training``: the run's US-101 training scenes (trained on: a collision there is a driver failing on a scene it
  imitated).

For each model and scene group: every window of 5 s (``prime`` frames before it) with every present vehicle
controlled, deterministic actions; the fraction of vehicle-steps colliding, the number of windows with a collision,
and **events**: a vehicle colliding in a window, merged over windows when the same vehicle of the same recording
starts colliding within 1 s of its previous onset (the same conflict seen from neighbouring starts).

    python benchmarks/realism/us101_collision_events.py --out benchmarks/results/us101_collision_events
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd

sys.path.insert(0, str(Path(__file__).resolve().parent))
import long_horizon_common as lh

HORIZON = 50
#: onsets of one vehicle each within this many recording frames of the previous one are one event
MERGE_FRAMES = 10
#: a collision starting less than this behind the vehicle's leader (one step before) is a rear-end. Units: m
INTO_LEADER_GAP = 1.5
#: a step-to-step jump of the lane offset larger than this is a lane change (the offset is to the new lane's centre).
#: Units: m
LANE_CHANGE_JUMP = 1.5
RESULTS = "benchmarks/results"  # model paths are relative to the repository root
DEFAULT_MODELS = [
    *(f"psgail_seed{s}={RESULTS}/long_horizon_v6_recdisc4/models/psgail_seed{s}.zip" for s in (0, 1, 2)),
    *(f"psgail_seed{s}={RESULTS}/long_horizon_v6_more_seeds/models/psgail_seed{s}.zip" for s in (3, 4)),
    *(f"rail_seed{s}={RESULTS}/long_horizon_v6_recdisc4/models/rail_seed{s}.zip" for s in (0, 1, 2)),
    *(f"rail_seed{s}={RESULTS}/long_horizon_v6_more_seeds/models/rail_seed{s}.zip" for s in (3, 4)),
    *(f"gail_seed{s}={RESULTS}/long_horizon_v6_recdisc4/models/gail_seed{s}.zip" for s in (0, 1, 2)),
]
DEFAULT_RUN = lh.REPO / RESULTS / "long_horizon_v6_recdisc4" / "runs" / "psgail_seed0.json"


def scene_groups(run_record: Path, validation: list[str]) -> dict[str, list[str]]:
    """US-101 file names per group: the verdict's ``validation`` scenes, and the selection and training files of a
    run record."""
    rec = json.loads(run_record.read_text())
    sel = rec["selection"]
    selection = [Path(f).name for part in sel["parts"] for f in part["files"] if "US101" in Path(f).name]
    training = [Path(f).name for f in sel["train_files"] if "US101" in Path(f).name]
    overlap = (set(selection) | set(training)) & set(validation)
    if overlap:
        raise ValueError(f"{run_record}: scenes {sorted(overlap)} are both validation and selection/training scenes")
    return {"validation": validation, "selection": selection, "training": training}


def group_scenes(run_record: Path) -> tuple[dict[str, list[str]], dict[str, list[Any]]]:
    """The file names of :func:`scene_groups` and the loaded scenes of each group (the US-101 scenes loaded once)."""
    train, val = lh.load_us101()  # the verdict's split
    by_name = {Path(s.source).name: s for s in [*train, *val]}
    groups = scene_groups(run_record, [Path(s.source).name for s in val])
    return groups, {g: [by_name[f] for f in files] for g, files in groups.items()}


def all_windows(sim: Any, horizon: int, prime: int) -> list[Any]:
    """Every window of every recording with all its present vehicles controlled (the verdict's ``"all"`` windows,
    each once)."""
    from sb3_psgail.sim.simulator import InstanceSpec

    specs = []
    for k, counts in enumerate(sim.window_counts(horizon, prime)):  # once per recording
        for start in np.flatnonzero(counts >= 1):  # once per window
            cand = sim.window_candidates(k, int(start), horizon, prime)
            specs.append(InstanceSpec(scene=k, start=int(start), controlled=cand.astype(np.int64), horizon=horizon))
    return specs


def events(df: pd.DataFrame, column: str = "is_colliding") -> pd.DataFrame:
    """Distinct collision events: per (scene, vehicle), onsets (recording frame of a window's first colliding step)
    more than :data:`MERGE_FRAMES` apart."""
    hit = df[df[column]]
    if hit.empty:
        return pd.DataFrame(columns=["scene_id", "vehicle_id", "onset_frame", "windows"])
    onsets = (
        hit.assign(frame=hit["start_frame"] + hit["step"])
        .groupby(["scene_id", "rollout", "vehicle_id"], as_index=False)["frame"]
        .min()
        .sort_values(["scene_id", "vehicle_id", "frame"])
    )
    rows = []
    for (scene, vid), g in onsets.groupby(["scene_id", "vehicle_id"]):  # once per colliding vehicle
        frames = g["frame"].to_numpy()
        new = np.r_[True, np.diff(frames) > MERGE_FRAMES]
        for cluster in np.split(frames, np.flatnonzero(new)[1:]):  # once per event
            rows.append({"scene_id": scene, "vehicle_id": int(vid), "onset_frame": int(cluster[0]), "windows": len(cluster)})
    return pd.DataFrame(rows)


def lane_changes(df: pd.DataFrame) -> pd.DataFrame:
    """Per (rollout, vehicle): whether the log (``log``) and the simulation (``sim``) change lanes in the window, and
    the lane-offset error at the window's last step (``lateral_error``)."""
    rows = df.sort_values(["rollout", "vehicle_id", "step"])
    per_vehicle = rows.groupby(["rollout", "vehicle_id"])
    jumps = pd.DataFrame(
        {
            "log": per_vehicle["logged_lane_offset"].diff().abs() > LANE_CHANGE_JUMP,
            "sim": per_vehicle["lane_offset"].diff().abs() > LANE_CHANGE_JUMP,
        }
    )
    out = jumps.groupby([rows["rollout"], rows["vehicle_id"]]).any()
    last = per_vehicle.tail(1).set_index(["rollout", "vehicle_id"])
    return out.join((last["lane_offset"] - last["logged_lane_offset"]).rename("lateral_error"))


def lane_record(lanes: pd.DataFrame) -> dict[str, Any]:
    """How many vehicle-windows of :func:`lane_changes` change lanes in the log and in the simulation, and the summed
    squared lane-offset error at the last step over those where neither does (pooled into an in-lane lateral RMSE by
    :func:`table`)."""
    in_lane = lanes[~lanes["log"] & ~lanes["sim"]]
    return {
        "vehicle_windows": len(lanes),
        "log_lane_changes": int(lanes["log"].sum()),
        "sim_lane_changes": int(lanes["sim"].sum()),
        "in_lane_windows": len(in_lane),
        "in_lane_lateral_sq_sum": float((in_lane["lateral_error"] ** 2).sum()),
    }


def onset_rows(df: pd.DataFrame, **before: tuple[str, int]) -> pd.DataFrame:
    """Each vehicle's first colliding row in a window, with ``prev_gap`` (its gap to its leader one step before),
    ``at_start`` (it collides from the window's first step) and ``into_leader`` (``prev_gap`` under
    :data:`INTO_LEADER_GAP`, not at the start); ``before`` adds columns NAME=(column, steps) read that many steps
    earlier."""
    rows = df.sort_values(["rollout", "vehicle_id", "step"])
    per_vehicle = rows.groupby(["rollout", "vehicle_id"])
    shifted = {"prev_gap": ("gap_to_leader", 1), **before}
    rows = rows.assign(
        first_row=per_vehicle["step"].transform("min"),
        **{name: per_vehicle[column].shift(steps) for name, (column, steps) in shifted.items()},
    )
    first = rows[rows["is_colliding"]].groupby(["rollout", "vehicle_id"]).head(1)
    at_start = first["step"] == first["first_row"]
    return first.assign(at_start=at_start, into_leader=~at_start & (first["prev_gap"] < INTO_LEADER_GAP))


def onset_kinds(df: pd.DataFrame, lanes: pd.DataFrame | None = None) -> dict[str, Any]:
    """Where the simulated collisions start (each vehicle's first colliding step in a window): ``into_leader`` when
    the vehicle's gap to its own leader was under :data:`INTO_LEADER_GAP` one step before (it drove into the vehicle
    ahead), ``at_start`` when it collides from the window's first step, else ``other`` (a neighbour beside it, a
    vehicle cutting in, or one driving into it from behind); with each onset's step and the distance between its
    simulated and logged lane offset there, for pooled medians; and how many of the colliding vehicles change lanes
    in the window in the log (``log_lane_change``) or in the simulation (``sim_lane_change``; ``lanes``: the
    :func:`lane_changes` of ``df`` when already computed)."""
    first = onset_rows(df)
    at_start, into = first["at_start"], first["into_leader"]
    lanes = lane_changes(df) if lanes is None else lanes
    changes = lanes.loc[pd.MultiIndex.from_frame(first[["rollout", "vehicle_id"]])]
    return {
        "onsets": len(first),
        "into_leader": int(into.sum()),
        "at_start": int(at_start.sum()),
        "other": int((~into & ~at_start).sum()),
        "log_lane_change": int(changes["log"].sum()),
        "sim_lane_change": int(changes["sim"].sum()),
        "steps": first["step"].astype(int).tolist(),
        "lane_offset_errors_m": (first["lane_offset"] - first["logged_lane_offset"]).abs().round(4).tolist(),
    }


def measure(df: pd.DataFrame, logged: bool = False) -> dict[str, Any]:
    column = "logged_is_colliding" if logged else "is_colliding"
    ev = events(df, column)
    per_window = df.groupby("rollout")[column].any()
    lanes = None if logged else lane_changes(df)
    return {
        **({} if lanes is None else {"onset_kinds": onset_kinds(df, lanes), "lanes": lane_record(lanes)}),
        "collision_rate": float(df[column].mean()),
        "colliding_steps": int(df[column].sum()),
        "vehicle_steps": len(df),
        "windows": int(per_window.size),
        "windows_with_collision": int(per_window.sum()),
        "events": len(ev),
        "event_list": ev.to_dict("records"),
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--models", default=",".join(DEFAULT_MODELS), help="NAME=ZIP,... (the algorithm is NAME's prefix)")
    p.add_argument("--add-models", default="", help="more NAME=ZIP,... after --models")
    p.add_argument("--run-record", type=Path, default=DEFAULT_RUN, help="a run JSON whose selection/training files to use")
    lh.add_output_args(p, "events.json")
    args = p.parse_args(argv)
    if lh.rewrite_table(args, "events.json", table):
        return

    from sb3_psgail.evaluation import BASELINES, evaluate
    from sb3_psgail.sim.simulator import Simulator

    groups, scenes = group_scenes(args.run_record)
    sims = {g: Simulator(group) for g, group in scenes.items()}
    specs = {g: all_windows(sim, HORIZON, lh.PRIME) for g, sim in sims.items()}

    methods: dict[str, Any] = dict(lh.parse_models([*args.models.split(","), *args.add_models.split(",")]))
    methods["constant_velocity"] = (None, None)
    methods["idm_mobil"] = (None, None)

    out: dict[str, Any] = {
        "command": " ".join(["python", *sys.argv]),
        "groups": groups,
        "horizon": HORIZON,
        "merge_frames": MERGE_FRAMES,
        "methods": {},
        "provenance": lh.provenance(),
    }
    t0 = time.perf_counter()
    for name, (cls, path) in methods.items():  # once per model
        model = BASELINES[name]() if cls is None else cls.load(str(path))
        res: dict[str, Any] = {"model": None if path is None else str(path.relative_to(lh.REPO))}
        for g, sim in sims.items():  # once per scene group
            df = evaluate(model, None, instances=specs[g], horizon=HORIZON, simulator=sim, method=name)
            res[g] = measure(df)
            if name == "constant_velocity":
                out.setdefault("logged_replay", {})[g] = measure(df, logged=True)
        out["methods"][name] = res
        print(name, {g: (res[g]["collision_rate"], res[g]["events"]) for g in sims}, flush=True)
    out["wall_s"] = time.perf_counter() - t0
    args.out.mkdir(parents=True, exist_ok=True)
    lh.write_json(args.out / "events.json", out)
    (args.out / "table.md").write_text(table(out))
    print(table(out))


def table(out: dict[str, Any]) -> str:
    """Rates and vehicle events per scene group, pooled over each method's seeds (all seeds, then seeds 0-2: the
    committed models), then per seed; ``held out`` is validation and selection together."""
    groups = list(out["groups"])
    rows = dict(out["methods"])
    rows["logged_replay"] = out["logged_replay"]
    columns = [*([g] for g in groups), ["validation", "selection"], groups]
    names_of_columns = [*groups, "held out", "all 21 scenes"]
    head = "| method | " + " | ".join(f"{c} rate | {c} vehicle events (windows)" for c in names_of_columns) + " |"
    lines = [head, "|" + "---|" * (2 * len(columns) + 1)]
    families: dict[str, list[str]] = {}
    for name in rows:
        families.setdefault(name.split("_seed")[0], []).append(name)

    def cells(names: list[str]) -> str:
        parts = []
        for col in columns:  # once per column
            steps = sum(rows[n][g]["vehicle_steps"] for n in names for g in col)
            coll = sum(rows[n][g]["colliding_steps"] for n in names for g in col)
            ev = sum(rows[n][g]["events"] for n in names for g in col)
            win = sum(rows[n][g]["windows_with_collision"] for n in names for g in col)
            parts.append(f"{coll / steps:.4f} | {ev} ({win})")
        return " | ".join(parts)

    for fam, names in families.items():  # once per method family
        if len(names) == 1:
            lines.append(f"| {fam} | {cells(names)} |")
            continue
        lines.append(f"| **{fam}** ({len(names)} seeds, pooled) | {cells(names)} |")
        committed = [n for n in names if n.rsplit("_seed", 1)[-1] in ("0", "1", "2")]
        if 1 < len(committed) < len(names):
            lines.append(f"| {fam} seeds 0-2 (the committed models), pooled | {cells(committed)} |")
        lines += [f"| &nbsp; {n} | {cells([n])} |" for n in names]
    lines += [
        "",
        "| method | onsets (vehicle x window) | not into its own leader | into its own leader | from the first step | "
        "median onset step | median lane-offset error at onset [m] | changing lanes in the log | in the simulation |",
        "|---|---|---|---|---|---|---|---|---|",
    ]

    def records(key: str, count: str) -> Iterator[tuple[str, list[dict[str, Any]]]]:
        """Each family's ``key`` records over its models and groups, those with a nonzero ``count``."""
        for fam, names in families.items():  # once per method family
            recs = [out["methods"][n][g].get(key, {}) for n in names if n in out["methods"] for g in groups]
            recs = [r for r in recs if r.get(count)]
            if recs:
                yield fam, recs

    for fam, kinds in records("onset_kinds", "onsets"):  # once per method family with collisions
        n_on = sum(k["onsets"] for k in kinds)
        share = {key: sum(k[key] for k in kinds) / n_on for key in ("other", "into_leader", "at_start")}
        step = float(np.median([s for k in kinds for s in k["steps"]]))
        err = float(np.median([e for k in kinds for e in k["lane_offset_errors_m"]]))
        lane = [sum(k.get(key, 0) for k in kinds) for key in ("log_lane_change", "sim_lane_change")]
        lines.append(
            f"| {fam} | {n_on} | {share['other']:.0%} | {share['into_leader']:.0%} | {share['at_start']:.0%} | {step:.0f} "
            f"| {err:.2f} | {lane[0]} | {lane[1]} |"
        )
    lines += [
        "",
        "| method | vehicle-windows | changing lanes in the log | in the simulation | lane-offset RMSE at 5 s where "
        "neither changes lanes [m] |",
        "|---|---|---|---|---|",
    ]
    for fam, recs in records("lanes", "vehicle_windows"):  # once per method family
        n_vw = sum(r["vehicle_windows"] for r in recs)
        rmse = np.sqrt(sum(r["in_lane_lateral_sq_sum"] for r in recs) / sum(r["in_lane_windows"] for r in recs))
        lines.append(
            f"| {fam} | {n_vw} | {sum(r['log_lane_changes'] for r in recs) / n_vw:.1%} | "
            f"{sum(r['sim_lane_changes'] for r in recs) / n_vw:.1%} | {rmse:.2f} |"
        )
    n_win = {g: out["methods"]["constant_velocity"][g]["windows"] for g in groups}
    lines.append("")
    lines.append("Windows per group: " + ", ".join(f"{g} {n_win[g]} ({len(out['groups'][g])} scenes)" for g in groups))
    lines.append(
        "A vehicle event is one vehicle colliding, counted once over the windows that reproduce it (a collision of two "
        "controlled vehicles is two events); in brackets the number of windows with any collision."
    )
    return "\n".join(lines) + "\n"


if __name__ == "__main__":
    main()
