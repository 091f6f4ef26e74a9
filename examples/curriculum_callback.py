"""The PS-GAIL curriculum as an ordinary SB3 callback: the number of controlled vehicles per scene grows in stages.

``PSGAIL(curriculum={...})`` builds this callback itself; here it is passed to ``learn()`` by hand, next to a
callback of one's own that prints each stage, which is how to combine it with other callbacks or another algorithm.

Run: ``python examples/curriculum_callback.py [--iterations N]`` (the embedded synthetic traffic, about a minute).
"""

from __future__ import annotations

import argparse

import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from sb3_psgail import PSGAIL, CurriculumCallback, DrivingVecEnv
from sb3_psgail.data import synthetic_scenes
from sb3_psgail.experts import extract_demonstrations


class PrintAgents(BaseCallback):
    """Print the agents per scene of each rollout."""

    def _on_rollout_start(self) -> None:
        k = self.training_env.get_attr("agents_per_scene", indices=[0])[0]
        print(f"iteration {self.model.n_iterations}: {k} agents per scene")

    def _on_step(self) -> bool:
        return True


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__)
    p.add_argument("--iterations", type=int, default=6)
    args = p.parse_args()
    th.set_num_threads(1)

    scenes = synthetic_scenes(on_ramp=True, inflow=0.6, ramp_inflow=0.25)  # dense traffic with an on-ramp
    env = DrivingVecEnv(scenes, n_slots=30, agents_per_scene=5, horizon=40, seed=0)
    demos = extract_demonstrations(scenes, simulator=env.sim)
    model = PSGAIL("MlpGruPolicy", env, demos, n_steps=40, batch_size=600, curriculum=None, seed=0)
    curriculum = CurriculumCallback(start=5, increment=5, every_n_iterations=2, max_agents=15)
    model.learn(args.iterations * 30 * 40, callback=[curriculum, PrintAgents()])


if __name__ == "__main__":
    main()
