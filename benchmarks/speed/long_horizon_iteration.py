"""Time and peak memory of PS-GAIL iterations at the paper's scale: 100 slots x 200 steps, 100 agents per scene.

One instance of 100 controlled vehicles on the synthetic long road (``benchmarks/realism/long_horizon_common.py``:
2 km, on-ramp, more than 300 vehicles present over a 20 s window), episodes of 200 steps (20 s), one rollout of 200
steps per iteration (20 000 policy steps), then the discriminator (10 epochs, batch 1 000) and the TRPO update.
Reported: the wall time of each iteration and its parts (rollout / discriminator / policy, from the trainer's own
timers when it logs them), and the process's peak resident memory (``ru_maxrss``) before the model is built and
after the iterations.

Run (from the repository root)::

    python benchmarks/speed/long_horizon_iteration.py --iterations 2
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "realism"))
import long_horizon_common as lh  # noqa: E402

OUT = lh.REPO / "benchmarks" / "results" / "long_horizon_iteration"


def peak_rss_mib() -> float:
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # kB on Linux


def main(argv: list[str] | None = None) -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--iterations", type=int, default=2)
    p.add_argument("--n-slots", type=int, default=100)
    p.add_argument("--agents", type=int, default=100)
    p.add_argument("--n-steps", type=int, default=200)
    p.add_argument("--horizon", type=int, default=200)
    p.add_argument("--disc-epochs", type=int, default=10)
    p.add_argument("--out", default=str(OUT / "result.json"))
    ns = p.parse_args(argv)

    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback

    from sb3_psgail.adversarial import PSGAIL
    from sb3_psgail.envs import DrivingVecEnv
    from sb3_psgail.sim.simulator import Simulator

    th.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    t0 = time.perf_counter()
    ts = lh.training_set({"synthetic": 1.0})
    sim = Simulator(ts.scenes)
    env = DrivingVecEnv(
        ts.scenes, n_slots=ns.n_slots, agents_per_scene=ns.agents, horizon=ns.horizon, prime_steps=lh.PRIME, seed=0,
        simulator=sim,
    )  # fmt: skip
    demos, counts = lh.demonstrations(ts, sim)
    data_s = time.perf_counter() - t0
    rss_before = peak_rss_mib()
    model = PSGAIL(
        "MlpGruPolicy",
        env,
        demos,
        n_steps=ns.n_steps,
        gamma=0.99,
        batch_size=1000,
        seed=0,
        device="cpu",
        **{lh.trainer_kwargs_name(): {"n_epochs": ns.disc_epochs, "batch_size": 1000}},
    )
    from stable_baselines3.common.logger import configure

    log_dir = Path(ns.out).parent / "train_log"
    model.set_logger(configure(str(log_dir), ["csv"]))
    marks: list[float] = []

    class Marks(BaseCallback):
        def _on_step(self) -> bool:
            return True

        def _on_rollout_start(self) -> None:
            marks.append(time.perf_counter())

        def _on_rollout_end(self) -> None:
            marks.append(time.perf_counter())

    t1 = time.perf_counter()
    model.learn(ns.iterations * ns.n_slots * ns.n_steps, callback=Marks())
    t_end = time.perf_counter()
    rss_after = peak_rss_mib()
    # marks: start/end of each rollout; an iteration runs from one rollout start to the next (the last to t_end)
    starts, ends = marks[0::2], marks[1::2]
    nexts = [*starts[1:], t_end]
    iterations = [
        {"wall_s": n - s, "rollout_s": e - s, "train_s": n - e} for s, e, n in zip(starts, ends, nexts, strict=False)
    ]
    import pandas as pd

    progress = pd.read_csv(log_dir / "progress.csv") if (log_dir / "progress.csv").exists() else None
    timers: dict[str, Any] = {}
    if progress is not None:
        for key in progress.columns:
            if key.startswith("time/"):
                timers[key] = progress[key].tolist()
    result = {
        "what": "PS-GAIL iterations, 100 slots x 200 steps, one instance of 100 agents on the synthetic long road",
        "settings": vars(ns),
        "data": {"synthetic": lh.SYNTH, "expert_pairs": counts, "vehicles": ts.scenes[0].num_vehicles},
        "policy_steps_per_iteration": ns.n_slots * ns.n_steps,
        "setup_data_s": data_s,
        "learn_s": t_end - t1,
        "iterations": iterations,
        "trainer_timers": timers,
        "peak_rss_mib_before_model": rss_before,
        "peak_rss_mib_after": rss_after,
        "provenance": lh.provenance(),
    }
    lh.write_json(Path(ns.out), result)
    print({k: result[k] for k in ("learn_s", "iterations", "peak_rss_mib_before_model", "peak_rss_mib_after")})


if __name__ == "__main__":
    main()
