"""Wall time of the default ``sb3-psgail train`` (the README's main job), with the machine's load recorded.

Issue 11: on a 2-core machine with one other busy process, torch's default of one thread per core made the default
train take 12 min 43 s. The CLI now uses one torch thread (``--threads 1``). This runs ``sb3-psgail train`` as a
subprocess (the default configuration unless flags are passed after ``--``), optionally next to ``--busy N``
spinning processes of its own, and records wall time, the child's CPU time and the load average before and after.

Run: ``python benchmarks/speed/cli_train_time.py [--busy 1] [--out benchmarks/results/cli_train_time/...] [-- --threads 2]``
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # benchmarks/, for provenance
from provenance import git, machine_info


def _spin() -> None:  # pragma: no cover - a competing busy process
    while True:
        pass


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--busy", type=int, default=0, help="busy processes of our own to run alongside (the load)")
    parser.add_argument("--out", default="benchmarks/results/cli_train_time/cli_train_time.json")
    parser.add_argument("train_args", nargs="*", help="extra flags for 'sb3-psgail train' (after --)")
    args = parser.parse_args()
    commit = git("rev-parse", "--short", "HEAD")  # at the start: the code the child imports
    busy = [mp.Process(target=_spin, daemon=True) for _ in range(args.busy)]
    for p in busy:
        p.start()
    try:
        with tempfile.TemporaryDirectory(prefix="cli_train_time_") as tmp:
            cmd = [sys.executable, "-m", "sb3_psgail.cli.main", "train", "--output", str(Path(tmp) / "run"),
                   "--no-progress-bar", *args.train_args]  # fmt: skip
            env = {k: v for k, v in os.environ.items() if k not in ("OMP_NUM_THREADS", "MKL_NUM_THREADS")}
            load_before = os.getloadavg()
            start = time.perf_counter()
            proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
            wall = time.perf_counter() - start
            load_after = os.getloadavg()
    finally:
        for p in busy:
            p.terminate()
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        sys.exit(f"train failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    verdict = [line for line in proc.stdout.splitlines() if "beat" in line]
    row = {
        "command": " ".join(["sb3-psgail", *cmd[3:]]),
        "commit": commit,
        "wall_s": round(wall, 1),
        "child_user_s": round(usage.ru_utime, 1),
        "child_system_s": round(usage.ru_stime, 1),
        "busy_processes_of_ours": args.busy,
        "loadavg_before": load_before,
        "loadavg_after": load_after,
        "verdict": verdict,
        "machine": machine_info(),
    }
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(row, indent=2))
    print(json.dumps({k: v for k, v in row.items() if k != "machine"}, indent=2))


if __name__ == "__main__":
    main()
