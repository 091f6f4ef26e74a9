"""Seconds for the reproduction's whole validation protocol of one model, old code against new, side by side (issue 10).

The protocol is ``reproduce_paper.evaluate_method`` as the reproduction runs it for every model: on the validation
scenes, deterministic rollouts of ``eval_rollouts`` instances at each count of controlled vehicles (1, 5, 10, 20,
all), their summaries and the Fig. 3 sweep, then ``realism_rollouts`` instances x ``realism_samples`` stochastic
simulations with all vehicles controlled for the realism score. ``--scale small`` (the default): 100 instances per
count and 30 x 8 realism rollouts, 40 steps each; ``--scale paper``: 1000 and 100 x 16. Target: <= 60 s for one model
on this 2-core machine with one torch thread.

Each timed run is a fresh process (one BLAS and one torch thread) that loads the scenes (from the scene cache) and the
model, then times ``evaluate_method``, which also builds the validation simulator, as in the reproduction. Runs
alternate between the **old** code, the ``sb3_psgail/evaluation`` package as of ``--old-ref`` (a git commit) laid
over a copy of the current package, so only the evaluation code differs, and the **new** code of this checkout, so
both see the same load. Each run writes the evaluation it computed; the script checks that old and new give the same
JSON to the last digit and records the check.

Run (from the repository root)::

    python benchmarks/speed/evaluation_protocol.py --repeats 3
    python benchmarks/speed/evaluation_protocol.py --scale paper --repeats 1 \\
        --out benchmarks/results/evaluation_protocol/evaluation_protocol_paper.json
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import hashlib  # noqa: E402
import json  # noqa: E402
import shlex  # noqa: E402
import shutil  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tarfile  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

REPO = Path(__file__).resolve().parents[2]
BENCH = REPO / "benchmarks"
sys.path[:0] = [str(BENCH), str(BENCH / "realism")]  # provenance; reproduce_paper
DEFAULT_MODEL = BENCH / "results" / "reproduce_small_v2_full" / "models" / "psgail_seed0.zip"
#: the commit before the evaluation speed-ups of issue 10
DEFAULT_OLD_REF = "dfc04fd"


def worker(args: argparse.Namespace) -> None:
    """One timed protocol in this process; prints one JSON line."""
    import torch as th

    th.set_num_threads(1)
    import reproduce_paper as rp

    import sb3_psgail
    import sb3_psgail.evaluation as ev

    cfg, _ = rp.parse_args(["--scale", args.scale])
    rp.load_split(cfg.data)  # the scene cache, read once before timing (the reproduction's workers do the same)
    t0 = time.perf_counter()
    if args.method == "constant_velocity":
        method: Any = ev.BASELINES["constant_velocity"]()
        stochastic = False
    else:
        from sb3_psgail.adversarial import GAIL, PSGAIL

        cls = GAIL if Path(args.model).name.startswith("gail") else PSGAIL
        method = cls.load(args.model, device="cpu")
        stochastic = True
    load_s = time.perf_counter() - t0
    # time every evaluate() call of the protocol (evaluate_method imports the name from the package when it runs)
    calls: list[dict[str, Any]] = []
    evaluate = ev.evaluate

    def timed(*a: Any, **kw: Any) -> Any:
        w = time.perf_counter()
        df = evaluate(*a, **kw)
        calls.append(
            {
                "n_controlled": str(kw.get("n_controlled")),
                "n_samples": int(kw.get("n_samples", 1)),
                "rows": len(df),
                "s": time.perf_counter() - w,
            }
        )
        return df

    ev.evaluate = timed
    load_before = os.getloadavg()[0]
    wall, cpu = time.perf_counter(), time.process_time()
    result = rp.evaluate_method(cfg, method, args.method, stochastic_realism=stochastic)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    text = json.dumps(result, sort_keys=True, default=rp._json_default)
    print(
        json.dumps(
            {
                "wall_s": wall,
                "cpu_s": cpu,
                "model_load_s": load_s,
                "load_1min_before": load_before,
                "load_1min_after": os.getloadavg()[0],
                "evaluate_calls": calls,
                "result_sha256": hashlib.sha256(text.encode()).hexdigest(),
                "package": sb3_psgail.__file__,
                "evaluation_package": ev.__file__,
            }
        )
    )


def old_tree(ref: str, into: Path) -> Path:
    """A copy of the current package with ``sb3_psgail/evaluation`` as of ``ref``; returns the folder to import from."""
    shutil.copytree(REPO / "sb3_psgail", into / "sb3_psgail", ignore=shutil.ignore_patterns("__pycache__"))
    shutil.rmtree(into / "sb3_psgail" / "evaluation")
    archive = subprocess.run(
        ["git", "archive", "--format=tar", ref, "sb3_psgail/evaluation"], cwd=REPO, capture_output=True, check=True
    ).stdout
    tar_path = into / "old.tar"
    tar_path.write_bytes(archive)
    with tarfile.open(tar_path) as tar:
        tar.extractall(into, filter="data")
    return into


def run_one(code: str, path: Path, args: argparse.Namespace, method: str) -> dict[str, Any]:
    pythonpath = os.pathsep.join([str(path), str(BENCH), str(BENCH / "realism")])
    env = {**os.environ, "PYTHONPATH": pythonpath, "OMP_NUM_THREADS": "1"}
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", "--scale", args.scale, "--model", str(args.model)]
    cmd += ["--method", method]
    out = subprocess.run(cmd, env=env, cwd=REPO, capture_output=True, text=True)
    if out.returncode != 0:
        raise RuntimeError(f"{code} worker failed:\n{out.stderr[-4000:]}")
    rec = json.loads(out.stdout.strip().splitlines()[-1])
    rec["code"] = code
    return rec


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scale", choices=["small", "paper"], default="small")
    p.add_argument("--model", default=str(DEFAULT_MODEL), help="a saved PSGAIL/GAIL zip")
    p.add_argument("--methods", default="model,constant_velocity", help="comma list of: model, constant_velocity")
    p.add_argument("--repeats", type=int, default=3, help="runs of each (code, method), old and new alternating")
    p.add_argument("--old-ref", default=DEFAULT_OLD_REF, help="git commit of the old sb3_psgail/evaluation")
    p.add_argument("--code", default="old,new", help="which code to time: old, new or both")
    p.add_argument("--out", default=None, help="JSON path (default: benchmarks/results/evaluation_protocol/...)")
    p.add_argument("--worker", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--method", default="model", help=argparse.SUPPRESS)
    args = p.parse_args()
    if args.worker:
        worker(args)
        return
    from provenance import git, machine_info

    codes = [c for c in args.code.split(",") if c]
    methods = [m for m in args.methods.split(",") if m]
    machine = machine_info()
    with tempfile.TemporaryDirectory() as tmp:
        paths = {"new": REPO, "old": old_tree(args.old_ref, Path(tmp))}
        runs: list[dict[str, Any]] = []
        for r in range(args.repeats):  # old and new alternate so that both see the same load
            for method in methods:
                for code in codes:
                    rec = run_one(code, paths[code], args, method)
                    rec.update(method=method, repeat=r)
                    runs.append(rec)
                    print(f"{method:18s} {code}: {rec['wall_s']:6.2f} s wall, {rec['cpu_s']:6.2f} s cpu", flush=True)
    summary: dict[str, Any] = {}
    for method in methods:
        per: dict[str, Any] = {}
        for code in codes:
            mine = [r for r in runs if r["method"] == method and r["code"] == code]
            per[code] = {
                "wall_s_median": float(np.median([r["wall_s"] for r in mine])),
                "wall_s_min": float(np.min([r["wall_s"] for r in mine])),
                "cpu_s_median": float(np.median([r["cpu_s"] for r in mine])),
                "runs": len(mine),
                "result_sha256": sorted({r["result_sha256"] for r in mine}),
            }
        if "old" in per and "new" in per:
            per["speedup_wall_median"] = per["old"]["wall_s_median"] / per["new"]["wall_s_median"]
            per["speedup_cpu_median"] = per["old"]["cpu_s_median"] / per["new"]["cpu_s_median"]
            per["identical_results"] = per["old"]["result_sha256"] == per["new"]["result_sha256"] and (
                len(per["new"]["result_sha256"]) == 1
            )
        if "new" in per:
            per["meets_60s_target"] = per["new"]["wall_s_median"] <= 60.0
        summary[method] = per
    cfg_cmd = [sys.executable, "benchmarks/realism/reproduce_paper.py", "--scale", args.scale]
    out = Path(args.out or BENCH / "results" / "evaluation_protocol" / f"evaluation_protocol_{args.scale}.json")
    record = {
        "command": shlex.join([sys.executable, *sys.argv]),
        "protocol": "reproduce_paper.evaluate_method (" + shlex.join(cfg_cmd) + " settings) for one model",
        "scale": args.scale,
        "model": str(Path(args.model).resolve().relative_to(REPO)) if "model" in methods else None,
        "old_ref": args.old_ref,
        "old_code": f"sb3_psgail/evaluation as of {args.old_ref}, over the current rest of the package",
        "git_commit": git("rev-parse", "HEAD"),
        "git_dirty_files": [ln for ln in git("status", "--porcelain").splitlines() if ln],
        "torch_threads": 1,
        "machine": {**machine, "load_average_end": os.getloadavg()},
        "summary": summary,
        "runs": runs,
    }
    out.write_text(json.dumps(record, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    print(f"wrote {out}")


if __name__ == "__main__":
    main()
