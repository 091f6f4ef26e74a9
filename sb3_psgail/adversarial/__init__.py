"""Adversarial imitation: the WGAN-GP discriminator, its reward wrapper, and the GAIL / PS-GAIL trainers."""

from sb3_psgail.adversarial.bc import BCResult, behavior_clone
from sb3_psgail.adversarial.inputs import demonstration_arrays, demonstration_sequences
from sb3_psgail.adversarial.trainer import AdversarialTrainer
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator, gradient_penalty
from sb3_psgail.adversarial.gail import GAIL
from sb3_psgail.adversarial.presets import PRESETS
from sb3_psgail.adversarial.psgail import PSGAIL
from sb3_psgail.adversarial.rail import RAIL
from sb3_psgail.adversarial.reward_wrapper import VecDiscriminatorReward, WrappedRewardCallback

__all__ = [
    "GAIL",
    "PRESETS",
    "PSGAIL",
    "RAIL",
    "AdversarialTrainer",
    "BCResult",
    "DiscriminatorTrainer",
    "VecDiscriminatorReward",
    "WGANGPDiscriminator",
    "WrappedRewardCallback",
    "behavior_clone",
    "demonstration_arrays",
    "demonstration_sequences",
    "gradient_penalty",
]
