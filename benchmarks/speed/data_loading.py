"""Data-path timings moved out of the unit tests: the synthetic traffic generator and the preprocessed-scene cache.

Measures, on one thread (OMP/MKL/OPENBLAS_NUM_THREADS=1), the best of ``--repeats`` runs of:

- :func:`simulate_traffic` for the small and large presets (targets: < 2 s and < 30 s);
- :func:`load_scenes` of a 160 000-row (about 11 MiB) NGSIM file, on a cache miss (parse, smooth, split and write the
  cache) and on a hit (read the cache back); target: a hit under 5 s and faster than the miss.

Usage::

    python benchmarks/speed/data_loading.py --repeats 3
"""

# ruff: noqa: E402  (the thread settings must precede the numpy import)
from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse
import json
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path


from sb3_psgail.testing.scenes import write_random_ngsim_txt as write_ngsim
from sb3_psgail.data.loading import load_scenes
from sb3_psgail.data.synthetic import SyntheticConfig, simulate_traffic


def best_of(repeats: int, fn: Callable[[], object], before: Callable[[], None] | None = None) -> float:
    """Fewest seconds of ``repeats`` calls of ``fn`` (``before`` runs untimed ahead of each)."""
    times = []
    for _ in range(repeats):
        if before is not None:
            before()
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=3, help="runs per figure; the best is reported")
    args = parser.parse_args()
    out: dict[str, float] = {
        "synthetic_small_s": best_of(args.repeats, lambda: simulate_traffic(SyntheticConfig.small())),
        "synthetic_large_s": best_of(args.repeats, lambda: simulate_traffic(SyntheticConfig.large())),
    }
    with tempfile.TemporaryDirectory() as tmp:
        path = write_ngsim(Path(tmp) / "big.txt", n_vehicles=400, frames=400)
        store = Path(tmp) / "cache"
        out["ngsim_file_mib"] = path.stat().st_size / 2**20
        out["cache_miss_s"] = best_of(
            args.repeats,
            lambda: load_scenes(path, cache_dir=store, max_frames_per_scene=600),
            before=lambda: shutil.rmtree(store, ignore_errors=True),
        )
        out["cache_hit_s"] = best_of(args.repeats, lambda: load_scenes(path, cache_dir=store, max_frames_per_scene=600))
    from provenance import result_provenance

    out["provenance"] = result_provenance()
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
