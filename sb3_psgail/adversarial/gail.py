"""GAIL: the single-agent baseline, one learned vehicle per scene among logged ones."""

from __future__ import annotations

from typing import ClassVar

from sb3_psgail.adversarial.trainer import AdversarialTrainer


class GAIL(AdversarialTrainer):
    """Generative adversarial imitation learning with one controlled vehicle per scene instance.

    The env's slots are filled with independent single-agent scenes (100 slots = 100 scenes), every other vehicle
    replaying the log; at test time the learned policy may drive many vehicles, which is where PS-GAIL's training
    differs. Same constructor and methods as :class:`~sb3_psgail.adversarial.psgail.PSGAIL`, so a comparison swaps
    one class name.

    Paper: https://arxiv.org/abs/1606.03476 (GAIL); the single-agent driving baseline of https://arxiv.org/abs/1803.01044
    Code: sisl/ngsim_env (single-agent configuration)

    See :class:`~sb3_psgail.adversarial.trainer.AdversarialTrainer` for the parameters.
    """

    fixed_agents_per_scene: ClassVar[int | None] = 1
