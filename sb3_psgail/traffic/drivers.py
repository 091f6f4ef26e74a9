"""Traffic drivers: what drives every vehicle of a traffic scene except the ego.

The set of traffic vehicles changes from step to step (they enter and leave as in the recording), so a traffic driver
keeps whatever it remembers per vehicle in arrays over the flat vehicles of the simulator state, and acts on the
vehicles it is given in one vectorised call:

- :class:`ReplayTraffic`: the recording (``follows_log``; never asked to act);
- :class:`ConstantVelocityTraffic`: zero acceleration and turn rate;
- :class:`IDMTraffic`: IDM + MOBIL (:class:`~sb3_psgail.evaluation.baselines.IDMDriver`), its per-vehicle desired
  speed (the speed at entry), target lane and lane-change timer kept per vehicle;
- :class:`LearnedTraffic`: a trained recurrent policy, one batched forward pass for all traffic vehicles of all
  scenes, each vehicle's GRU state carried across steps and reset (to zeros) at its first step.

:func:`make_traffic` turns ``"replay"``, ``"idm"``, ``"constant_velocity"``, a pretrained driver's name, a model file,
a loaded model or a driver into one of these.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from sb3_psgail.evaluation.baselines import IDMDriver, IDMParams
from sb3_psgail.evaluation.drivers import _predict_recurrent, _recurrent_policy
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.features import NUM_FEATURES

if TYPE_CHECKING:
    from sb3_psgail.sim.simulator import Simulator, SimState


class TrafficDriver:
    """Base of the traffic drivers: per-vehicle memory over the flat vehicles of the state, and the act call.

    Subclasses override :meth:`act`, and :meth:`_fresh` / :meth:`_arrays` where they remember something per vehicle.
    """

    #: True: the traffic replays the recording and :meth:`act` is never called
    follows_log: ClassVar[bool] = False
    #: the name results use
    name: str = "traffic"

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        """Forget every vehicle; the state now has ``num_vehicles`` flat vehicles.

        :param num_vehicles: vehicles of the state (all instances)
        :param rng: the driver's random generator
        """
        self.rng = rng
        self.num_vehicles = int(num_vehicles)
        self._fresh(np.arange(self.num_vehicles), self.num_vehicles)

    def remap(self, old_of_new: np.ndarray) -> None:
        """Follow a re-assembly of the state: new flat vehicle ``i`` was old vehicle ``old_of_new[i]`` (-1: new).

        :param old_of_new: (num_new_vehicles,) int64
        """
        old_of_new = np.asarray(old_of_new, dtype=np.int64)
        kept = old_of_new >= 0
        src = np.where(kept, old_of_new, 0)
        for name in self._arrays():
            old = getattr(self, name)
            setattr(self, name, old[src] if len(old) else np.zeros(len(src), dtype=old.dtype))
        self.num_vehicles = len(old_of_new)
        self._fresh(np.flatnonzero(~kept), self.num_vehicles)

    def _arrays(self) -> tuple[str, ...]:
        """Names of the per-vehicle numpy attributes (first axis over the flat vehicles)."""
        return ()

    def _fresh(self, vehicles: np.ndarray, num_vehicles: int) -> None:
        """Initialise the memory of ``vehicles`` (all of it when ``len(vehicles) == num_vehicles`` after a reset)."""

    def act(
        self, observations: np.ndarray, vehicles: np.ndarray, entered: np.ndarray, state: SimState, simulator: Simulator
    ) -> np.ndarray:
        """Actions of the traffic vehicles.

        :param observations: (n, NUM_FEATURES) features of ``vehicles``
        :param vehicles: (n,) flat indices of the traffic vehicles present now, increasing
        :param entered: (n,) True where the vehicle acts for the first time (it just entered)
        :param state: the current state
        :param simulator: the simulator
        :return: (n, 2) normalised (accel, turn rate) in [-1, 1]
        """
        raise NotImplementedError


class ReplayTraffic(TrafficDriver):
    """The recording: every traffic vehicle follows its log and does not react to the ego."""

    follows_log = True
    name = "replay"


class ConstantVelocityTraffic(TrafficDriver):
    """Zero acceleration and zero turn rate from each vehicle's entry on."""

    name = "constant_velocity"

    def act(
        self, observations: np.ndarray, vehicles: np.ndarray, entered: np.ndarray, state: SimState, simulator: Simulator
    ) -> np.ndarray:
        n = len(vehicles)
        return dynamics.normalize_action(np.zeros(n), np.zeros(n), simulator.dynamics_config)


class IDMTraffic(TrafficDriver):
    """IDM + MOBIL (see :class:`~sb3_psgail.evaluation.baselines.IDMDriver`) for a changing set of vehicles.

    The desired speed of each vehicle is its speed when it enters (at least 1 m/s), unless ``params.desired_speed``
    sets one for all.

    :param params: model parameters
    :param mobil: allow lane changes
    """

    name = "idm"

    def __init__(self, params: IDMParams | None = None, mobil: bool = True) -> None:
        self._driver = IDMDriver(params, mobil=mobil)
        self._v0 = np.zeros(0)
        self._target = np.zeros(0, dtype=np.int64)
        self._since_change = np.zeros(0)

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        self._driver.reset(0, rng)
        super().reset(num_vehicles, rng)

    def _arrays(self) -> tuple[str, ...]:
        return ("_v0", "_target", "_since_change")

    def _fresh(self, vehicles: np.ndarray, num_vehicles: int) -> None:
        if len(self._v0) != num_vehicles:
            self._v0 = np.resize(self._v0, num_vehicles)
            self._target = np.resize(self._target, num_vehicles)
            self._since_change = np.resize(self._since_change, num_vehicles)
        self._v0[vehicles] = np.nan  # set from the speed at the vehicle's first step
        self._target[vehicles] = -1
        self._since_change[vehicles] = np.inf

    def act(
        self, observations: np.ndarray, vehicles: np.ndarray, entered: np.ndarray, state: SimState, simulator: Simulator
    ) -> np.ndarray:
        from dataclasses import replace

        d = self._driver
        p = d.params
        new = vehicles[entered | np.isnan(self._v0[vehicles])]
        self._v0[new] = p.desired_speed if p.desired_speed is not None else np.maximum(state.speed[new], 1.0)
        # the IDMDriver acts on state.controlled with its memory for exactly those vehicles: lend it theirs
        d.num_vehicles = len(vehicles)
        d._v0, d._target, d._since_change = self._v0[vehicles], self._target[vehicles], self._since_change[vehicles]
        actions = d.act(observations, replace(state, controlled=vehicles), simulator)
        self._target[vehicles], self._since_change[vehicles] = d._target, d._since_change
        return actions


class LearnedTraffic(TrafficDriver):
    """A trained recurrent policy driving all traffic vehicles, in one batched forward pass per step.

    Each vehicle has its own GRU state, kept in one (n_layers, num_vehicles, hidden) float32 array over the flat
    vehicles of the state; a vehicle's state starts at zeros at its first step (``episode_start``), as in training. A
    feed-forward SB3 model is called through ``predict`` without a state.

    :param model: an SB3 model or policy with ``predict`` (our PSGAIL / GAIL / RecurrentTRPO, contrib's RecurrentPPO)
    :param deterministic: use the mode of the action distribution
    :param name: name in results
    """

    name = "learned"

    def __init__(self, model: Any, deterministic: bool = True, name: str | None = None) -> None:
        if not callable(getattr(model, "predict", None)):
            raise TypeError(f"{type(model).__name__} has no predict(); pass an SB3 model, a policy or a TrafficDriver")
        shape = getattr(getattr(model, "observation_space", None), "shape", None)
        if shape is not None and tuple(shape) != (NUM_FEATURES,):
            raise ValueError(
                f"the traffic model's observation space has shape {tuple(shape)}; traffic drivers observe the "
                f"{NUM_FEATURES} features, shape ({NUM_FEATURES},)"
            )
        act_shape = getattr(getattr(model, "action_space", None), "shape", None)
        if act_shape is not None and tuple(act_shape) != (2,):
            raise ValueError(f"the traffic model's action space has shape {tuple(act_shape)}, the simulator's is (2,)")
        self.model = model
        self.deterministic = deterministic
        self.name = name or "learned"
        self._policy = _recurrent_policy(model)
        self._hidden = np.zeros((0, 0, 0), dtype=np.float32)
        # deterministic actions of our GRU policies on CPU call the layers directly (the same numbers; see the test)
        self._fast = _GruMode(self._policy) if deterministic and _GruMode.supports(self._policy) else None
        if self._policy is not None:
            self._policy.set_training_mode(False)

    def reset(self, num_vehicles: int, rng: np.random.Generator) -> None:
        super().reset(num_vehicles, rng)
        if not self.deterministic:
            import torch as th

            th.manual_seed(int(rng.integers(2**31 - 1)))

    def _arrays(self) -> tuple[str, ...]:
        return ()

    def _fresh(self, vehicles: np.ndarray, num_vehicles: int) -> None:
        if self._policy is None:
            return
        layers, _, size = self._policy.lstm_hidden_state_shape
        if self._hidden.shape != (layers, num_vehicles, size):
            self._hidden = np.zeros((layers, num_vehicles, size), dtype=np.float32)
        # zeros are also what episode_start gives at a vehicle's first step; set here so remapped rows start clean
        self._hidden[:, vehicles] = 0.0

    def remap(self, old_of_new: np.ndarray) -> None:
        if self._policy is not None:
            old_of_new = np.asarray(old_of_new, dtype=np.int64)
            if self._hidden.shape[1]:
                self._hidden = self._hidden[:, np.where(old_of_new >= 0, old_of_new, 0)]
            else:
                self._hidden = np.zeros((self._hidden.shape[0], len(old_of_new), self._hidden.shape[2]), np.float32)
        super().remap(old_of_new)

    def act(
        self, observations: np.ndarray, vehicles: np.ndarray, entered: np.ndarray, state: SimState, simulator: Simulator
    ) -> np.ndarray:
        obs = np.asarray(observations, dtype=np.float32)
        if len(vehicles) == 0:
            return np.zeros((0, 2))
        if self._policy is None:
            actions, _ = self.model.predict(obs, deterministic=self.deterministic)
            return np.asarray(actions, dtype=np.float64).reshape(len(obs), 2)
        h = self._hidden[:, vehicles]
        if self._fast is not None:
            actions, self._hidden[:, vehicles] = self._fast(obs, h, entered)
        else:
            import torch as th

            h_t = th.as_tensor(h, device=self._policy.device)
            actions, (h_new, _) = _predict_recurrent(self._policy, obs, (h_t, h_t), entered, self.deterministic)
            self._hidden[:, vehicles] = h_new.cpu().numpy()
        return np.asarray(actions, dtype=np.float64).reshape(len(obs), 2)


class _GruMode:
    """The deterministic action of a GRU policy in one step, its layers called directly (no distribution objects).

    The same layers and the same torch kernels as contrib's ``get_distribution`` (features extractor, GRU with the
    state zeroed where an episode starts, actor MLP, ``action_net``); the mode of a diagonal Gaussian is its mean,
    then ``tanh`` where the policy squashes its actions, and the clip to the action space that ``predict`` applies.
    What it saves is the Python around them: ``nn.Module`` calls, the GRU's argument checks, the tensor conversions
    of ``predict``. :class:`~sb3_psgail.common.normalization.ExpertNormalizedExtractor`'s z-score is computed in
    numpy (the same float32 subtraction, division and clip as its torch ops).

    :param policy: a policy for which :meth:`supports` holds
    """

    def __init__(self, policy: Any) -> None:
        from sb3_psgail.common.normalization import ExpertNormalizedExtractor

        self.policy = policy
        self.gru = policy.lstm_actor
        ext = policy.pi_features_extractor
        self._normalize = isinstance(ext, ExpertNormalizedExtractor)
        self._extractor = ext
        self._actor_net = policy.mlp_extractor.policy_net
        self._actor_empty = len(self._actor_net) == 0
        self._low, self._high = policy.action_space.low, policy.action_space.high
        self._squash = bool(getattr(policy, "squash_actions", False))
        import torch as th
        from torch import _VF
        from torch.nn import functional

        self._th, self._vf, self._linear = th, _VF, functional.linear

    @staticmethod
    def supports(policy: Any) -> bool:
        """Whether the direct path gives ``predict``'s deterministic actions: a CPU GRU actor (one direction,
        sequence-first) with a diagonal Gaussian head over a flat Box, an ``nn.Sequential`` actor MLP, without SB3's
        own output squashing."""
        if policy is None:
            return False
        from stable_baselines3.common.distributions import DiagGaussianDistribution
        from torch import nn

        gru = getattr(policy, "lstm_actor", None)
        return (
            isinstance(gru, nn.GRU)
            and not gru.bidirectional
            and not gru.batch_first
            and gru.bias
            and isinstance(getattr(policy, "action_dist", None), DiagGaussianDistribution)
            and isinstance(getattr(getattr(policy, "mlp_extractor", None), "policy_net", None), nn.Sequential)
            and isinstance(getattr(policy, "action_net", None), nn.Linear)
            and not policy.squash_output
            and len(policy.observation_space.shape) == 1
            and policy.device.type == "cpu"
        )

    def __call__(self, obs: np.ndarray, hidden: np.ndarray, episode_start: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Actions and next GRU states.

        :param obs: (n, obs_dim) float32
        :param hidden: (n_layers, n, hidden) float32 GRU states (a copy: rows where an episode starts are zeroed here)
        :param episode_start: (n,) bool
        :return: (n, action_dim) float32 actions and the (n_layers, n, hidden) float32 next states
        """
        th = self._th
        policy, gru = self.policy, self.gru
        if policy.training:
            policy.set_training_mode(False)
        hidden[:, episode_start] = 0.0
        # np.minimum(np.maximum(.)) is np.clip's (and torch.clamp's) result at a fraction of its fixed cost per call
        with th.inference_mode():
            if self._normalize:
                ext = self._extractor
                z = np.minimum(np.maximum((obs - ext.mean.numpy()) / ext.std.numpy(), -ext.clip), ext.clip)
                features = th.from_numpy(z)
            else:
                features = self._extractor(th.from_numpy(obs))
            # what nn.GRU.forward calls after its checks, with the list of weights it keeps current (a reloaded model)
            out, h_new = self._vf.gru(
                features.unsqueeze(0), th.from_numpy(hidden), gru._flat_weights, True, gru.num_layers, 0.0, False, False,
                False,
            )  # fmt: skip
            latent = out[0] if self._actor_empty else self._actor_net(out[0])
            mean = self._linear(latent, policy.action_net.weight, policy.action_net.bias)
            if self._squash:
                mean = th.tanh(mean)
            actions = mean.numpy()
            h_next = h_new.numpy()
        return np.minimum(np.maximum(actions, self._low), self._high), h_next


#: the traffic drivers by name
TRAFFIC_DRIVERS: dict[str, type[TrafficDriver]] = {
    "replay": ReplayTraffic,
    "idm": IDMTraffic,
    "constant_velocity": ConstantVelocityTraffic,
}
_ALIASES = {"cv": "constant_velocity", "logged_replay": "replay", "idm_mobil": "idm"}


def load_policy(path: str | os.PathLike, device: str = "cpu") -> Any:
    """The policy of a model saved by SB3 or sb3-psgail (a ``.zip``), without the trainer around it.

    The discriminator, the optimizers and the expert statistics stay in the file: driving needs the policy only. A
    model saved while the discriminator was called "critic" is read through the same name conversion as
    :meth:`~sb3_psgail.adversarial.trainer.AdversarialTrainer.load`.

    :param path: the saved model
    :param device: torch device of the policy
    :return: the policy (an SB3 ``BasePolicy``), in evaluation mode
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    from sb3_psgail.adversarial.inputs import renamed_model_zip

    file = Path(path)
    if not file.is_file():
        raise FileNotFoundError(f"{file}: no such model file")
    data, params, _ = load_from_zip_file(renamed_model_zip(str(file)), device=device)
    if data is None or "policy_class" not in data or "policy" not in params:
        raise ValueError(f"{file}: not a model saved by Stable-Baselines3 / sb3-psgail (no policy_class or policy.pth)")
    policy = data["policy_class"](
        data["observation_space"], data["action_space"], lambda _: 0.0, **(data.get("policy_kwargs") or {})
    )
    policy.load_state_dict(params["policy"])
    policy.to(device)
    policy.set_training_mode(False)
    return policy


def _pretrained_names() -> tuple[str, ...]:
    from sb3_psgail.pretrained import PRETRAINED

    return tuple(PRETRAINED)


def model_file(spec: str | os.PathLike) -> tuple[Path, str] | None:
    """The model zip that ``spec`` names and the name to show for it: a pretrained driver's name (its shipped copy,
    else the checkout's result folder) or an existing file (its stem); None when it is neither."""
    if str(spec) in _pretrained_names():
        from sb3_psgail.pretrained import load_pretrained_path

        return load_pretrained_path(str(spec)), str(spec)
    path = Path(spec)
    return (path, path.stem) if path.is_file() else None


def make_traffic(traffic: Any, deterministic: bool = True) -> TrafficDriver:
    """A traffic driver from a name, a model file, a loaded model or policy, or a driver (returned as is).

    :param traffic: ``"replay"``, ``"idm"``, ``"constant_velocity"`` (``"cv"``), the name of a pretrained driver
        (:data:`sb3_psgail.pretrained.PRETRAINED`, e.g. ``"us101-i80-psgail"``), a path to a saved model (``.zip``),
        an object with ``predict``, or a :class:`TrafficDriver`
    :param deterministic: for models: use the mode of the action distribution
    """
    if isinstance(traffic, TrafficDriver):
        return traffic
    if isinstance(traffic, str) and _ALIASES.get(traffic, traffic) in TRAFFIC_DRIVERS:
        return TRAFFIC_DRIVERS[_ALIASES.get(traffic, traffic)]()
    if isinstance(traffic, (str, os.PathLike)):
        found = model_file(traffic)
        if found is None:
            raise ValueError(
                f"traffic={str(traffic)!r} is neither a traffic driver name ({', '.join(sorted(TRAFFIC_DRIVERS))}), "
                f"a pretrained driver ({', '.join(sorted(_pretrained_names()))}) nor an existing model file"
            )
        return LearnedTraffic(load_policy(found[0]), deterministic=deterministic, name=found[1])
    if callable(getattr(traffic, "predict", None)):
        return LearnedTraffic(traffic, deterministic=deterministic, name=type(traffic).__name__)
    raise TypeError(
        f"traffic must be a name ({', '.join(sorted(TRAFFIC_DRIVERS))}), a model file, a model with predict() or a "
        f"TrafficDriver, got {type(traffic).__name__}"
    )
