"""Run one benchmark script on two revisions of the code, interleaved, and keep both results in one JSON.

Each revision runs from its own checkout (a temporary ``git worktree``) with its own copy of the benchmark script, so a
benchmark whose imports moved between the revisions still runs on both. Runs alternate base, head, base, head ... so
that a change in the machine's load hits both sides alike; every run writes its own JSON, and the chosen figures
(``--metric``, dotted paths into that JSON) are gathered with their ratio head / base.

Usage::

    python benchmarks/speed/compare_revisions.py --base dfc04fd --rounds 2 \\
        --metric in_process.10x10.steps_per_s_best -- benchmarks/speed/vec_env_throughput.py --repeats 3 --no-subproc
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]


def _git(*args: str, cwd: Path = ROOT) -> str:
    return subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True, text=True).stdout.strip()


def _dig(payload: Any, path: str) -> Any:
    """The value at a dotted path (list items by index); a KeyError names the missing step."""
    value = payload
    for step in path.split("."):
        if isinstance(value, list):
            value = value[int(step)]
        elif isinstance(value, dict) and step in value:
            value = value[step]
        else:
            raise KeyError(f"{path!r}: no {step!r} in the benchmark's JSON (keys: {sorted(value)[:20]})")
    return value


def _run(tree: Path, script: str, args: list[str], output_flag: str, out: Path) -> tuple[dict[str, Any], float]:
    env = {**os.environ, "PYTHONPATH": str(tree), "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    start = time.perf_counter()
    subprocess.run([sys.executable, script, *args, output_flag, str(out)], cwd=tree, env=env, check=True)
    return json.loads(out.read_text()), time.perf_counter() - start


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--base", required=True, help="the revision to compare against (a commit, branch or tag)")
    parser.add_argument("--head", default="HEAD", help="the revision under test (default: HEAD, committed state)")
    parser.add_argument("--rounds", type=int, default=2, help="base/head pairs to run")
    parser.add_argument("--metric", action="append", default=[], help="dotted path of a figure in the JSON")
    parser.add_argument("--output-flag", default="--output", help="the benchmark's flag for its JSON path")
    parser.add_argument("--out", type=Path, required=True, help="where to write the comparison JSON")
    parser.add_argument("script", help="the benchmark script, relative to the repository root")
    parser.add_argument("args", nargs=argparse.REMAINDER, help="arguments passed to the script (after --)")
    opts = parser.parse_args()
    args = opts.args[1:] if opts.args[:1] == ["--"] else opts.args
    if opts.rounds < 1:
        parser.error(f"--rounds must be at least 1, got {opts.rounds}")

    revisions = {"base": _git("rev-parse", opts.base), "head": _git("rev-parse", opts.head)}
    with tempfile.TemporaryDirectory() as tmp:
        trees = {}
        for side, rev in revisions.items():
            trees[side] = Path(tmp) / side
            _git("worktree", "add", "--detach", str(trees[side]), rev)
        try:
            runs: dict[str, list[dict[str, Any]]] = {"base": [], "head": []}
            for r in range(opts.rounds):
                for side in ("base", "head"):
                    payload, wall = _run(trees[side], opts.script, args, opts.output_flag, Path(tmp) / f"{side}{r}.json")
                    runs[side].append({"wall_s": wall, "result": payload})
                    print(f"round {r} {side}: {wall:.1f} s", flush=True)
        finally:
            for tree in trees.values():
                _git("worktree", "remove", "--force", str(tree))

    figures = {}
    for metric in opts.metric:
        values = {side: [float(_dig(run["result"], metric)) for run in runs[side]] for side in runs}
        medians = {side: statistics.median(v) for side, v in values.items()}
        figures[metric] = {**values, "median_base": medians["base"], "median_head": medians["head"],
                           "ratio_head_over_base": medians["head"] / medians["base"]}  # fmt: skip
    from provenance import result_provenance

    report = {
        "command": " ".join(["python", *sys.argv]),
        "provenance": result_provenance(),
        "script": opts.script,
        "args": args,
        "revisions": revisions,
        "rounds": opts.rounds,
        # settings the runs inherit (the kernels switch changes what the simulator runs)
        "environment": {k: os.environ.get(k) for k in ("SB3_PSGAIL_KERNELS", "OMP_NUM_THREADS")},
        "load_average_at_end": os.getloadavg(),
        "figures": figures,
        "runs": runs,
    }
    opts.out.parent.mkdir(parents=True, exist_ok=True)
    opts.out.write_text(json.dumps(report, indent=2) + "\n")
    for metric, fig in figures.items():
        print(f"{metric}: base {fig['median_base']:.4g}, head {fig['median_head']:.4g}, "
              f"head/base {fig['ratio_head_over_base']:.3f}")  # fmt: skip


if __name__ == "__main__":
    main()
