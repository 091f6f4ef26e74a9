"""RAIL: reward-augmented PS-GAIL, the discriminator's reward plus penalties for collision, going offroad and hard braking."""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.type_aliases import GymEnv

from sb3_psgail.adversarial.psgail import PSGAIL


class RAIL(PSGAIL):
    """Reward-augmented imitation learning: PS-GAIL whose reward adds the env's penalty reward.

    Paper: Bhattacharyya et al., "Simulating emergent properties of human driving
    behavior using multi-agent reward augmented imitation learning", ICRA 2019: the future work (i) of PS-GAIL
    Code: sisl/ngsim_env (reward augmentation in the env's reward); here the env reward of
    :class:`~sb3_psgail.envs.DrivingVecEnv`, :math:`-(w_c c_t + w_o o_t + w_h h_t)` with indicators of collision,
    offroad and hard brake (weights ``reward_weights`` of the env), is added to the normalised discriminator reward with
    weight ``penalty_weight``. The discriminator's term has unit variance after normalisation, so a weight of 1 makes one
    penalised step cost one standard deviation of the imitation reward.

    :param penalty_weight: weight of the env's penalty reward against the normalised discriminator reward
    :param kwargs: see :class:`~sb3_psgail.adversarial.psgail.PSGAIL`; ``reward_kwargs["env_reward_weight"]``, when
        given, must agree with ``penalty_weight``
    """

    def __init__(
        self,
        policy: str | type,
        env: GymEnv | None,
        demonstrations: Any = None,
        *,
        penalty_weight: float = 1.0,
        **kwargs: Any,
    ) -> None:
        if not penalty_weight >= 0:
            raise ValueError(f"penalty_weight must be >= 0, got {penalty_weight}")
        reward_kwargs = dict(kwargs.pop("reward_kwargs", None) or {})
        given = reward_kwargs.setdefault("env_reward_weight", penalty_weight)
        if given != penalty_weight:
            raise ValueError(f"reward_kwargs['env_reward_weight']={given} contradicts penalty_weight={penalty_weight}")
        self.penalty_weight = penalty_weight
        super().__init__(policy, env, demonstrations, reward_kwargs=reward_kwargs, **kwargs)
