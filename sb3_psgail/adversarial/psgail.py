"""PS-GAIL: one shared policy drives many vehicles of a scene, with a curriculum on how many."""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.type_aliases import GymEnv

from sb3_psgail.adversarial.trainer import AdversarialTrainer
from sb3_psgail.common.callbacks import CurriculumCallback


class PSGAIL(AdversarialTrainer):
    """Parameter-sharing GAIL: every controlled vehicle is one env slot of the same policy.

    Paper: https://arxiv.org/abs/1803.01044 (Bhattacharyya et al., "Multi-Agent Imitation Learning for Driving
    Simulation", IROS 2018)
    Code: sisl/ngsim_env (Julia simulator + rllab), re-implemented here on SB3

    With ``curriculum`` the number of controlled vehicles per scene grows during training (the paper: 10 → 50 by +10
    every 200 iterations); the schedule and its position are saved with the model, so a loaded model resumes it. A
    :class:`CurriculumCallback` may also be passed to ``learn`` directly instead.

    :param curriculum: a :class:`CurriculumCallback`, or its keyword arguments as a dict, or None; ``start=None``
        starts it at the env's ``agents_per_scene`` (read at the first ``learn``)
    :param kwargs: see :class:`~sb3_psgail.adversarial.trainer.AdversarialTrainer`
    """

    def __init__(
        self,
        policy: str | type,
        env: GymEnv | None,
        demonstrations: Any = None,
        *,
        curriculum: CurriculumCallback | dict[str, Any] | None = None,
        **kwargs: Any,
    ) -> None:
        if isinstance(curriculum, CurriculumCallback):
            curriculum = {
                "start": curriculum.start,
                "increment": curriculum.increment,
                "every_n_iterations": curriculum.every_n_iterations,
                "max_agents": curriculum.max_agents,
            }
        self.curriculum = dict(curriculum) if curriculum is not None else None
        if self.curriculum is not None:
            CurriculumCallback(**self.curriculum)  # validate the schedule now, before any training
        super().__init__(policy, env, demonstrations, **kwargs)

    def _extra_callbacks(self) -> list[BaseCallback]:
        if self.curriculum is None:
            return []
        if self.curriculum.get("start", 10) is None:
            # the env's setting at the first learn() fixes the schedule, which is then saved with the model
            self.curriculum["start"] = self.agents_per_scene
        return [CurriculumCallback(**self.curriculum, verbose=self.verbose)]
