"""Train PS-GAIL with a curriculum on the embedded synthetic highway traffic, then compare it with two baselines.

Run: ``python examples/train_psgail_synthetic.py`` (a few minutes on 2 CPU cores).
"""

from __future__ import annotations

import torch as th

from sb3_psgail import PSGAIL, DrivingVecEnv
from sb3_psgail.data import synthetic_scenes
from sb3_psgail.experts import extract_demonstrations
from sb3_psgail.evaluation import BASELINES, evaluate, summarize


def main() -> None:
    th.set_num_threads(1)  # one thread per process: torch's one per core thrashes a busy 2-core machine
    scenes = synthetic_scenes()  # seeded IDM + MOBIL traffic, written in NGSIM format and loaded back
    env = DrivingVecEnv(scenes, n_slots=50, agents_per_scene=10, horizon=100, seed=0)
    demos = extract_demonstrations(scenes, simulator=env.sim)
    model = PSGAIL(
        "MlpGruPolicy",
        env,
        demos,
        n_steps=100,
        batch_size=1000,
        curriculum={"start": 10, "increment": 10, "every_n_iterations": 5, "max_agents": 30},
        discriminator_trainer_kwargs={"n_epochs": 10},
        seed=0,
        verbose=0,
    )
    model.learn(20 * 50 * 100, progress_bar=True)
    model.save("runs/example_psgail")
    for name, method in (("psgail", model), ("constant_velocity", BASELINES["constant_velocity"]()),
                         ("idm_mobil", BASELINES["idm_mobil"]())):  # fmt: skip
        df = evaluate(method, scenes, n_controlled=20, n_rollouts=5, horizon=100, seed=1, method=name)
        result = summarize(df, name, realism=False)
        print(f"{name:18s} mean RMSE {result.mean_rmse}  rates {result.rates}")


if __name__ == "__main__":
    main()
