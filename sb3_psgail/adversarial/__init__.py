"""Adversarial imitation: the WGAN-GP critic, its reward wrapper, and the GAIL / PS-GAIL trainers."""

from sb3_psgail.adversarial.common import AdversarialTrainer, demonstration_arrays
from sb3_psgail.adversarial.critic import CriticTrainer, WGANGPCritic, gradient_penalty
from sb3_psgail.adversarial.gail import GAIL
from sb3_psgail.adversarial.psgail import PSGAIL
from sb3_psgail.adversarial.reward_wrapper import VecCriticReward, WrappedRewardCallback

__all__ = [
    "GAIL",
    "PSGAIL",
    "AdversarialTrainer",
    "CriticTrainer",
    "VecCriticReward",
    "WGANGPCritic",
    "WrappedRewardCallback",
    "demonstration_arrays",
    "gradient_penalty",
]
