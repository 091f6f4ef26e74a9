"""The reproduction with the long-horizon settings: PS-GAIL, GAIL (and RAIL) on both roads, judged at 5 s and 20 s.

Trains every method with the settings of one arm of ``long_horizon_ablation.py`` (``--arm``, the one chosen there)
on the training splits of both roads (``long_horizon_common.py``), 3 seeds each, and saves
``models/<algo>_seed<k>.zip`` (loadable with ``PSGAIL.load`` / ``GAIL.load`` / ``RAIL.load``). GAIL controls one
vehicle per instance throughout; PS-GAIL and RAIL follow the arm's curriculum. Every saved model, and constant
velocity and IDM, is evaluated:

- US-101 validation scenes, every vehicle controlled, 5 s;
- I-80 validation pairs, 20 s (follower controlled, leader replaying);
- the synthetic long road of generator seed 1 (never trained on), 100 agents controlled, 20 s, 4 instances.

``table.md`` gives mean ± std over seeds and the issue's targets with the margin by which each is met or missed.
Runs are resumable (``runs/<algo>_seed<k>.json``, written atomically as each finishes).

Run (from the repository root)::

    python benchmarks/realism/long_horizon_reproduce.py --arm b_20s --iterations 120 --out benchmarks/results/long_horizon_v1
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
import long_horizon_ablation as abl  # noqa: E402
import long_horizon_common as lh  # noqa: E402


def evaluate_baseline(name: str, out: str) -> dict[str, Any]:
    import torch as th

    from sb3_psgail.evaluation import BASELINES

    th.set_num_threads(1)
    rec = {
        "name": name,
        "arm": name,
        "seed": None,
        "evaluation": lh.evaluate_all(BASELINES[name](), name, with_synthetic=True),
        "provenance": lh.provenance(),
    }
    lh.write_json(Path(out) / "runs" / f"{name}.json", rec)
    return rec


def reuse_run(source: str, algo: str, seed: int, settings: dict[str, Any], out: str) -> dict[str, Any]:
    """Take a trained run of the ablation with the same settings: copy its model, evaluate it here (worker).

    The ablation's runs are evaluated without the synthetic long road; this adds it, so a reused run has every
    part of a trained one. Its training record (curves, selection, times, provenance of the training) is kept.
    """
    import shutil

    import torch as th

    th.set_num_threads(1)
    rec = json.loads((Path(source) / "runs" / f"{settings['arm']}_seed{seed}.json").read_text())
    mine = {k: v for k, v in settings.items() if k not in ("eval_synthetic", "arm", "algo")}
    theirs = {k: v for k, v in rec["settings"].items() if k not in ("eval_synthetic", "arm", "algo")}
    if mine != theirs or rec.get("algo", "psgail") != algo:
        raise ValueError(f"{source}: run {rec['name']} was trained with other settings: {theirs} (here: {mine})")
    model_path = Path(out) / "models" / f"{algo}_seed{seed}.zip"
    model_path.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(Path(source) / "models" / f"{settings['arm']}_seed{seed}.zip", model_path)
    loaded = lh.algo_class(algo).load(model_path, device="cpu")
    rec.update(
        name=f"{algo}_seed{seed}",
        arm=algo,
        reused_from=str((Path(source) / "runs" / f"{settings['arm']}_seed{seed}.json").resolve().relative_to(lh.REPO)),
        evaluation=lh.evaluate_all(loaded, f"{algo}_seed{seed}", with_synthetic=True),
        evaluation_provenance=lh.provenance(),
    )
    lh.write_json(Path(out) / "runs" / f"{algo}_seed{seed}.json", rec)
    return rec


#: (setting, metric, label, format)
SUMMARY: tuple[tuple[str, str, str, str], ...] = (
    ("us101_5s_all", "rmse_pos_5s", "US-101 5 s pos RMSE [m]", "{:.2f}"),
    ("us101_5s_all", "collision_rate", "collision", "{:.3f}"),
    ("us101_5s_all", "offroad_rate", "offroad", "{:.3f}"),
    ("us101_5s_all", "hard_brake_rate", "hard brake", "{:.3f}"),
    ("us101_5s_all", "hard_accel_frac", "\\|accel\\| > 3", "{:.3f}"),
    ("i80_20s", "rmse_pos_5s", "I-80 pos 5 s", "{:.1f}"),
    ("i80_20s", "rmse_pos_10s", "10 s", "{:.1f}"),
    ("i80_20s", "rmse_pos_20s", "20 s [m]", "{:.1f}"),
    ("i80_20s", "rmse_speed_20s", "speed RMSE 20 s [m/s]", "{:.2f}"),
    ("i80_20s", "collision_frac", "colliding", "{:.3f}"),
    ("i80_20s", "offroad_frac", "off road", "{:.3f}"),
    ("i80_20s", "speed_bias_end", "speed bias 20 s", "{:+.2f}"),
    ("synthetic_20s_100agents", "rmse_pos_20s", "synthetic 100 agents pos 20 s [m]", "{:.1f}"),
    ("synthetic_20s_100agents", "collision_rate", "collision", "{:.3f}"),
    ("synthetic_20s_100agents", "offroad_rate", "offroad", "{:.3f}"),
    ("synthetic_20s_100agents", "hard_brake_rate", "hard brake", "{:.3f}"),
)


def _values(runs: list[dict[str, Any]], part: str, key: str) -> np.ndarray:
    return np.array([r["evaluation"][part][key] for r in runs if part in r["evaluation"]], dtype=float)


def summary(out: Path) -> tuple[str, dict[str, Any]]:
    runs = [json.loads(p.read_text()) for p in sorted((out / "runs").glob("*.json"))]
    by: dict[str, list[dict[str, Any]]] = {}
    for r in runs:
        by.setdefault(r["arm"], []).append(r)
    order = [m for m in ("psgail", "gail", "rail", "constant_velocity", "idm_mobil") if m in by]
    table: dict[str, Any] = {}
    lines = ["| method | seeds | " + " | ".join(c[2] for c in SUMMARY) + " |", "|---" * (len(SUMMARY) + 2) + "|"]
    for m in order:
        cells = []
        table[m] = {"seeds": [r["seed"] for r in by[m]]}
        for part, key, _, fmt in SUMMARY:
            v = _values(by[m], part, key)
            if len(v) == 0:
                cells.append("–")
                continue
            std = float(v.std(ddof=1)) if len(v) > 1 else 0.0
            table[m][f"{part}/{key}"] = {"mean": float(v.mean()), "std": std, "values": v.tolist()}
            cells.append(fmt.format(v.mean()) + (" ± " + fmt.format(std).lstrip("+") if len(v) > 1 else ""))
        seeds = ",".join(str(s) for s in table[m]["seeds"] if s is not None) or "–"
        lines.append(f"| {m} | {seeds} | " + " | ".join(cells) + " |")
    text = "\n".join(lines) + "\n\n" + targets(table)
    return text, table


# The reward-augmented follow-up's emergent rates in the original repository's saved notebook (US-101, 100 agents, 20 s)
PUBLISHED_RAIL_RATES = {"collision_rate": 0.031, "offroad_rate": 0.007, "hard_brake_rate": 0.030}


def targets(t: dict[str, Any]) -> str:
    """The issue's targets against the seed means, with the margin (negative: missed by that much)."""

    def m(method: str, key: str) -> float:
        return float(t.get(method, {}).get(key, {}).get("mean", float("nan")))

    rows: list[tuple[str, float, float, str]] = []  # (target, value, bound, direction)
    ps, ga = "psgail", "gail"
    rows.append(("I-80 20 s: PS-GAIL position RMSE <= 25 m", m(ps, "i80_20s/rmse_pos_20s"), 25.0, "<="))
    rows.append(("I-80 20 s: PS-GAIL speed RMSE <= 2.0 m/s", m(ps, "i80_20s/rmse_speed_20s"), 2.0, "<="))
    rows.append(("I-80 20 s: PS-GAIL fraction colliding <= 0.005", m(ps, "i80_20s/collision_frac"), 0.005, "<="))
    rows.append(("I-80 20 s: PS-GAIL fraction off road <= 0.005", m(ps, "i80_20s/offroad_frac"), 0.005, "<="))
    rows.append(
        ("I-80 20 s: PS-GAIL position RMSE <= GAIL's", m(ps, "i80_20s/rmse_pos_20s"), m(ga, "i80_20s/rmse_pos_20s"), "<=")
    )
    cv = m("constant_velocity", "us101_5s_all/rmse_pos_5s")
    rows.append(("US-101 5 s: PS-GAIL below constant velocity", m(ps, "us101_5s_all/rmse_pos_5s"), cv, "<"))
    rows.append(("US-101 5 s: PS-GAIL <= GAIL", m(ps, "us101_5s_all/rmse_pos_5s"), m(ga, "us101_5s_all/rmse_pos_5s"), "<="))
    rows.append(("US-101 5 s: PS-GAIL \\|accel\\| > 3 below 0.02", m(ps, "us101_5s_all/hard_accel_frac"), 0.02, "<"))
    if "rail" in t:
        for rate in ("collision_rate", "offroad_rate", "hard_brake_rate"):
            rows.append(
                (
                    f"US-101 5 s: PS-GAIL {rate} <= RAIL's",
                    m(ps, f"us101_5s_all/{rate}"),
                    m("rail", f"us101_5s_all/{rate}"),
                    "<=",
                )
            )
    rows.append(("synthetic 100 agents 20 s: PS-GAIL position RMSE <= GAIL's", m(ps, "synthetic_20s_100agents/rmse_pos_20s"),
                 m(ga, "synthetic_20s_100agents/rmse_pos_20s"), "<="))  # fmt: skip
    if "rail" in t:
        for rate in ("collision_rate", "offroad_rate", "hard_brake_rate"):
            rows.append((f"synthetic 20 s: PS-GAIL {rate} <= RAIL's", m(ps, f"synthetic_20s_100agents/{rate}"),
                         m("rail", f"synthetic_20s_100agents/{rate}"), "<="))  # fmt: skip
    # the other reading of "below RAIL's": the follow-up paper's RAIL (US-101, 100 agents, 20 s; REFERENCE.md, section 6)
    for part, label in (("us101_5s_all", "US-101 5 s"), ("synthetic_20s_100agents", "synthetic 20 s")):
        for rate, bound in PUBLISHED_RAIL_RATES.items():
            rows.append((f"{label}: PS-GAIL {rate} <= published RAIL's", m(ps, f"{part}/{rate}"), bound, "<="))
    lines = ["| target (seed means) | value | bound | met | margin |", "|---|---|---|---|---|"]
    for name, value, bound, op in rows:
        ok = value <= bound if op == "<=" else value < bound
        lines.append(f"| {name} | {value:.4f} | {bound:.4f} | {'yes' if ok else 'NO'} | {bound - value:+.4f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--arm", default="b_20s", help="the settings of this ablation arm")
    p.add_argument("--algos", default="psgail,gail")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--iterations", type=int, default=120)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(lh.REPO / "benchmarks" / "results" / "long_horizon_v1"))
    p.add_argument("--table-only", action="store_true")
    p.add_argument(
        "--reuse", default=None, help="an ablation output folder: its runs of this arm (PS-GAIL) are evaluated, not retrained"
    )
    ns = p.parse_args(argv)
    out = Path(ns.out)
    out.mkdir(parents=True, exist_ok=True)
    if not ns.table_only:
        base = {**abl.BUDGET, **abl.ARMS[ns.arm], "iterations": ns.iterations, "eval_synthetic": True, "arm": ns.arm}
        tasks: list[tuple[Any, tuple[Any, ...], str]] = [
            (evaluate_baseline, (b, str(out)), b) for b in ("constant_velocity", "idm_mobil")
        ]
        for seed in [int(s) for s in ns.seeds.split(",") if s]:
            for algo in ns.algos.split(","):
                settings = {**base, "algo": algo}
                if algo == "rail":
                    settings.setdefault("penalty_weight", 0.3)
                done = ns.reuse and algo == "psgail" and (Path(ns.reuse) / "runs" / f"{ns.arm}_seed{seed}.json").exists()
                if done:
                    tasks.append((reuse_run, (ns.reuse, algo, seed, settings, str(out)), f"{algo}_seed{seed}"))
                else:
                    tasks.append((abl.train_run, (settings, algo, seed, str(out)), f"{algo}_seed{seed}"))
        pending = [t for t in tasks if not (out / "runs" / f"{t[2]}.json").exists()]
        print(f"{len(tasks) - len(pending)} kept, {len(pending)} to do", flush=True)
        t0 = time.perf_counter()
        with ProcessPoolExecutor(max_workers=ns.workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(fn, *args): label for fn, args, label in pending}
            for fut in as_completed(futures):
                try:
                    fut.result()
                    print(f"[{time.perf_counter() - t0:6.0f} s] done {futures[fut]}", flush=True)
                except Exception:
                    print(f"[{time.perf_counter() - t0:6.0f} s] FAILED {futures[fut]}\n{traceback.format_exc()}", flush=True)
    text, table = summary(out)
    (out / "table.md").write_text(text)
    lh.write_json(out / "table.json", {"table": table, "provenance": lh.provenance()})
    print(text)


if __name__ == "__main__":
    main()
