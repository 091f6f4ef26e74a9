"""The long-horizon reproduction through the command line: ``sb3-psgail train --recipe us101-i80-long`` for PS-GAIL,
GAIL and RAIL, seeds 0-2, each model then evaluated like ``long_horizon_reproduce.py`` evaluates its own (US-101 at
5 s every vehicle controlled, I-80 car following at 20 s, the synthetic long road with 100 agents at 20 s), and the
same summary table with the issue's targets.

The recipe keeps the best checkpoint (``keep_best``) on selection scenes that ``train`` holds out of its training
scenes (2 US-101 scenes evenly spread, the latest 8 I-80 training pairs); the verdict's scenes are the validation
scenes of ``long_horizon_common`` (the same files), never trained on or selected by.

Run (repository root)::

    OMP_NUM_THREADS=1 python benchmarks/realism/long_horizon_cli.py --workers 2 --out benchmarks/results/long_horizon_v4
    python benchmarks/realism/long_horizon_cli.py --table-only --out benchmarks/results/long_horizon_v4
    # a candidate change, without editing the recipe: more train flags after the recipe's
    OMP_NUM_THREADS=1 python benchmarks/realism/long_horizon_cli.py --train-args "--disc-sequence-length 4" --out DIR
"""

from __future__ import annotations

import argparse
import json
import shlex
import shutil
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parent))

import long_horizon_common as lh
import long_horizon_reproduce as lr

#: RAIL's penalty weight, as in the ablation's c_rail and the reproductions
RAIL_PENALTY = 0.3


def train_command(algo: str, seed: int, out: Path, extra: list[str] | None = None) -> list[str]:
    """The ``train`` command of one model; ``extra``: more ``train`` flags, after the recipe's (a candidate change)."""
    # the console script sb3-psgail, run by this interpreter
    entry = "import sys; from sb3_psgail.cli.main import main; sys.exit(main())"
    cmd = [sys.executable, "-c", entry, "train", "--recipe", "us101-i80-long", "--algo", algo, "--seed", str(seed)]
    if algo == "rail":
        cmd += ["--penalty-weight", str(RAIL_PENALTY)]
    cmd += list(extra or [])
    return [*cmd, "--no-progress-bar", "--no-tensorboard", "--output", str(out / "train" / f"{algo}_seed{seed}")]


def run_one(algo: str, seed: int, out: Path, extra: list[str] | None = None) -> None:
    """Train through the CLI (skipped when its run JSON exists), evaluate the saved model, write the run JSON."""
    name = f"{algo}_seed{seed}"
    if (out / "runs" / f"{name}.json").exists():
        return
    cmd = train_command(algo, seed, out, extra)
    log = out / "train_logs" / f"{name}.log"
    log.parent.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    with open(log, "w") as f:
        subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT, check=True, cwd=lh.REPO)
    train_wall = time.perf_counter() - t0
    run_dir = out / "train" / name
    (out / "models").mkdir(parents=True, exist_ok=True)
    shutil.copyfile(run_dir / "model.zip", out / "models" / f"{name}.zip")
    config = json.loads((run_dir / "config.json").read_text())
    cls = lh.algo_class(algo)
    model = cls.load(out / "models" / f"{name}.zip", device="cpu")
    evaluation = lh.evaluate_all(model, name, with_synthetic=True)
    rec = {
        "name": name,
        "arm": algo,
        "seed": seed,
        "algo": algo,
        "command": "sb3-psgail " + " ".join(cmd[3:]),
        "train_wall_s": train_wall,
        "kept": config.get("kept"),
        "selection": config.get("selection"),
        **training_fields(config),
        "evaluation": evaluation,
        "provenance": lh.provenance(),
    }
    lh.write_json(out / "runs" / f"{name}.json", rec)
    print(f"done {name}: train {train_wall:.0f} s, kept iteration {(config.get('kept') or {}).get('iteration')}", flush=True)


def training_fields(config: dict[str, Any]) -> dict[str, Any]:
    """What a run record keeps of its ``config.json`` for the pretrained cards: the settings, the iteration of the
    kept model and the training scenes per road."""
    keys = ("algo", "iterations", "n_slots", "n_steps", "horizon", "min_horizon", "gamma", "gae_lambda", "disc_epochs",
            "disc_batch_size", "disc_sequence_length", "curriculum_increment", "curriculum_every", "curriculum_max",
            "keep_best", "select_split", "penalty_weight")  # fmt: skip
    train = config["validation"]["train_files"]
    return {
        "settings": {k: config[k] for k in keys if k in config},
        "n_iterations": int((config.get("kept") or {}).get("iteration") or config["iterations"]),
        "data": {
            "scenes_per_road": {
                "us101": sum("ngsim_us101" in f for f in train),
                "i80": sum("ngsim_i80" in f for f in train),
            }
        },
    }


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", default="psgail,gail,rail")
    p.add_argument("--seeds", default="0,1,2")
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--out", default=str(lh.REPO / "benchmarks" / "results" / "long_horizon_v4"))
    p.add_argument("--baselines-from", default=str(lh.REPO / "benchmarks" / "results" / "long_horizon_v3" / "runs"))
    p.add_argument("--table-only", action="store_true")
    p.add_argument(
        "--train-args",
        default="",
        help="more train flags after the recipe's, e.g. '--disc-sequence-length 4' (a candidate without editing the recipe)",
    )
    ns = p.parse_args(argv)
    extra = shlex.split(ns.train_args)
    out = Path(ns.out)
    (out / "runs").mkdir(parents=True, exist_ok=True)
    for base in ("constant_velocity", "idm_mobil"):  # deterministic baselines on the same validation scenes
        src = Path(ns.baselines_from) / f"{base}.json"
        if src.exists() and not (out / "runs" / f"{base}.json").exists():
            shutil.copyfile(src, out / "runs" / f"{base}.json")
    if not ns.table_only:
        # seed-major: a cut-short run has every algorithm of the first seeds
        tasks = [(a, int(s)) for s in ns.seeds.split(",") for a in ns.algos.split(",")]
        with ThreadPoolExecutor(max_workers=ns.workers) as pool:
            futures = [pool.submit(run_one, a, s, out, extra) for a, s in tasks]
            for f in futures:
                try:
                    f.result()
                except Exception as exc:  # one failed run must not lose the others
                    print(f"FAILED: {exc}", flush=True)
    for path in sorted((out / "runs").glob("*_seed*.json")):  # records written before these fields existed
        rec = json.loads(path.read_text())
        config = out / "train" / rec["name"] / "config.json"
        if "settings" not in rec and config.exists():
            lh.write_json(path, {**rec, **training_fields(json.loads(config.read_text()))})
    text, table = lr.summary(out)
    (out / "table.md").write_text(text)
    lh.write_json(out / "table.json", {"table": table, "provenance": lh.provenance()})
    print(text)


if __name__ == "__main__":
    main()
