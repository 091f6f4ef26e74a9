"""The driver protocol of the evaluation, and the adapter that makes a trained model a driver.

:func:`~sb3_psgail.evaluation.rollout.evaluate` drives every method through :class:`Driver`: a trained model is
wrapped in a :class:`PolicyDriver` (:func:`as_driver`), and the rule-based baselines of
:mod:`sb3_psgail.evaluation.baselines` implement the protocol directly. All drivers see the controlled vehicles of every
scene instance at once, in slot order, and act on them in one vectorised call.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING, Any, ClassVar, Protocol, runtime_checkable

import numpy as np

from sb3_psgail.sim.features import NUM_FEATURES

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import Simulator, SimState


@runtime_checkable
class Driver(Protocol):
    """What :func:`~sb3_psgail.evaluation.rollout.evaluate` needs of a method.

    A driver may also set a class attribute ``follows_log = True``: its controlled vehicles are then replayed from the
    log and :meth:`act` is not called (only :class:`LoggedReplayDriver` does this).
    """

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        """Start new episodes for ``num_vehicles`` controlled vehicles (all instances start together).

        :param num_vehicles: number of controlled vehicles, over all instances
        :param rng: the driver's random generator for these episodes
        """

    def act(self, observations: np.ndarray, state: SimState, simulator: Simulator) -> np.ndarray:
        """Actions of the controlled vehicles.

        :param observations: (num_controlled, NUM_FEATURES) features, in slot order (``state.controlled``)
        :param state: the current state of all instances
        :param simulator: the simulator (roadway, dynamics bounds, log)
        :return: (num_controlled, 2) normalised (accel, turn rate) in [-1, 1]
        """
        ...


class BaseDriver:
    """Common defaults of the built-in drivers."""

    #: True: the controlled vehicles replay the log and ``act`` is never called by ``evaluate``
    follows_log: ClassVar[bool] = False
    #: the name results and figures use
    name: str = "driver"

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        self.num_vehicles = int(num_vehicles)
        self.rng = rng


def follows_log(driver: Any) -> bool:
    """Whether a driver's controlled vehicles replay the log (see :class:`Driver`)."""
    return bool(getattr(driver, "follows_log", False))


class PolicyDriver(BaseDriver):
    """A trained model as a driver: any object with SB3's ``predict(obs, state, episode_start, deterministic)``.

    Recurrent models (our PSGAIL/GAIL/RecurrentTRPO, contrib's RecurrentPPO) get their hidden state carried from step
    to step and ``episode_start`` set at the first step only; for feed-forward SB3 models the state stays None.
    Stochastic actions (``deterministic=False``) draw from torch's global generator, which :meth:`reset` seeds from
    the generator ``evaluate`` passes, so results are reproducible for a given seed.

    :param model: the model (an SB3 ``BaseAlgorithm`` or a policy)
    :param deterministic: use the mode of the action distribution
    :param observation_transform: applied to the (n, NUM_FEATURES) raw features before ``predict`` (e.g. a ``VecNormalize``'s
        ``normalize_obs``); our PS-GAIL models normalise inside the policy and need none
    :param name: name in results (default: the model's class name)
    :param fast_recurrent: for an sb3-contrib recurrent policy (ours included), run its ``_predict`` directly with the
        hidden state kept as a tensor under ``torch.inference_mode`` (the same actions as ``predict``, without its
        per-step conversions); False always calls ``predict``
    """

    def __init__(
        self,
        model: Any,
        deterministic: bool = True,
        observation_transform: Callable[[np.ndarray], np.ndarray] | None = None,
        name: str | None = None,
        fast_recurrent: bool = True,
    ) -> None:
        if not callable(getattr(model, "predict", None)):
            raise TypeError(f"{type(model).__name__} has no predict(); pass an SB3 model or a Driver")
        space = getattr(model, "observation_space", None)
        shape = getattr(space, "shape", None)
        if shape is not None and tuple(shape) != (NUM_FEATURES,):
            raise ValueError(f"the model's observation space has shape {tuple(shape)}, the simulator's is ({NUM_FEATURES},)")
        act_shape = getattr(getattr(model, "action_space", None), "shape", None)
        if act_shape is not None and tuple(act_shape) != (2,):
            raise ValueError(f"the model's action space has shape {tuple(act_shape)}, the simulator's is (2,)")
        self.model = model
        self.deterministic = deterministic
        self.observation_transform = observation_transform
        self.name = name or type(model).__name__
        self.fast_recurrent = fast_recurrent

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        super().reset(num_vehicles, rng)
        self._hidden: Any = None
        self._episode_start = np.ones(num_vehicles, dtype=bool)
        if not self.deterministic:
            import torch as th

            th.manual_seed(int(rng.integers(2**31 - 1)))

    def act(self, observations: np.ndarray, state: SimState, simulator: Simulator) -> np.ndarray:
        obs = np.asarray(observations, dtype=np.float32)
        if self.observation_transform is not None:
            obs = np.asarray(self.observation_transform(obs), dtype=np.float32)
        policy = _recurrent_policy(self.model) if self.fast_recurrent else None
        if policy is not None:
            actions, self._hidden = _predict_recurrent(policy, obs, self._hidden, self._episode_start, self.deterministic)
        else:
            actions, self._hidden = self.model.predict(
                obs, state=self._hidden, episode_start=self._episode_start, deterministic=self.deterministic
            )
        self._episode_start = np.zeros(self.num_vehicles, dtype=bool)
        return np.asarray(actions, dtype=np.float64).reshape(len(obs), 2)


def _recurrent_policy(model: Any) -> Any:
    """The model's sb3-contrib recurrent policy (the model itself if it is one), or None for any other model."""
    from gymnasium import spaces
    from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
    from stable_baselines3.common.preprocessing import is_image_space

    policy = model if isinstance(model, RecurrentActorCriticPolicy) else getattr(model, "policy", None)
    if not isinstance(policy, RecurrentActorCriticPolicy) or not isinstance(policy.action_space, spaces.Box):
        return None
    if not isinstance(policy.observation_space, spaces.Box) or is_image_space(policy.observation_space):
        return None
    return policy


def _predict_recurrent(
    policy: Any, obs: np.ndarray, hidden: tuple[Any, Any] | None, episode_start: np.ndarray, deterministic: bool
) -> tuple[np.ndarray, tuple[Any, Any]]:
    """contrib's ``RecurrentActorCriticPolicy.predict`` without its per-step conversions: the hidden state stays a
    tensor between steps, under ``torch.inference_mode``. The same ``_predict`` runs on the same values, so the actions
    (and the draws from torch's generator) are those of ``predict``.

    :param policy: the recurrent policy
    :param obs: (n, 66) float32 observations
    :param hidden: the ``(h, c)`` tensors returned by the last call, or None at the first step (zeros)
    :param episode_start: (n,) True where an episode starts
    :param deterministic: use the mode of the action distribution
    :return: (n, 2) actions, clipped to the action space as ``predict`` does, and the next ``(h, c)``
    """
    import torch as th

    policy.set_training_mode(False)
    with th.inference_mode():
        observation = th.as_tensor(obs.reshape((-1, *policy.observation_space.shape)), device=policy.device)
        if hidden is None:
            # (n_layers, 1, hidden) per env -> (n_layers, n, hidden), zeros as predict builds them
            zeros = th.zeros((policy.lstm_hidden_state_shape[0], len(obs), policy.lstm_hidden_state_shape[2]))
            hidden = (zeros.to(policy.device), zeros.to(policy.device))
        starts = th.as_tensor(episode_start, dtype=th.float32, device=policy.device)
        actions, states = policy._predict(observation, lstm_states=hidden, episode_starts=starts, deterministic=deterministic)
        out = actions.cpu().numpy().reshape((-1, *policy.action_space.shape))
    if policy.squash_output:
        out = policy.unscale_action(out)
    else:
        out = np.clip(out, policy.action_space.low, policy.action_space.high)
    return out, states


def as_driver(model_or_driver: Any, deterministic: bool = True) -> Any:
    """A :class:`Driver` for a driver (returned as is) or a model with ``predict`` (wrapped in :class:`PolicyDriver`).

    :param model_or_driver: the method to evaluate
    :param deterministic: for models: use the mode of the action distribution
    """
    if callable(getattr(model_or_driver, "act", None)) and callable(getattr(model_or_driver, "reset", None)):
        return model_or_driver
    if callable(getattr(model_or_driver, "predict", None)):
        return PolicyDriver(model_or_driver, deterministic=deterministic)
    raise TypeError(
        f"{type(model_or_driver).__name__} is neither a Driver (reset/act) nor a model with predict(): "
        "pass an SB3 / sb3_psgail model or one of sb3_psgail.evaluation.baselines"
    )


def driver_name(driver: Any) -> str:
    """The name a driver goes by in results."""
    return str(getattr(driver, "name", None) or type(driver).__name__)
