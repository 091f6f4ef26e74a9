"""The adversarial imitation loop shared by GAIL and PS-GAIL: a recurrent TRPO generator against a WGAN-GP discriminator.

Each iteration (one ``learn`` round of SB3's on-policy loop):

1. collect ``n_steps`` steps on every env slot; :class:`VecDiscriminatorReward` gives each step the discriminator's
(normalised)
   score of the observation and the action as its reward;
2. train the discriminator for ``n_epochs`` on the new policy samples (plus the replay of the last iterations) against the
   expert pairs;
3. make one trust-region step of the policy on the rewards of step 1 and fit the value function.

The rewards of an iteration come from the discriminator before that iteration's update, as in imitation's GAIL (the
original rllab code re-scored the batch after the discriminator update). Unlike imitation's ``AdversarialTrainer``, which owns
a separate generator, the trainer *is* the generator algorithm (a :class:`RecurrentTRPO` subclass), so SB3's
``learn``, callbacks, progress bar, logger, ``predict``, ``save``/``load`` and ``set_env`` apply to the whole model.

The helpers around the trainer live in ``inputs.py``, ``discriminator_interface.py``, ``diagnostics.py``,
``presets.py`` and ``bc.py``.
"""

from __future__ import annotations

import io
import os
import pathlib
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback, CallbackList, ConvertCallback
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from sb3_psgail.common.files import partial_path, remove_stale_partials
from sb3_psgail.adversarial.bc import BCResult, behavior_clone
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, WGANGPDiscriminator, discriminator_optimizer_kwargs
from sb3_psgail.adversarial.discriminator.trainer import DEFAULT_N_EPOCHS, LEGACY_DEFAULT_N_EPOCHS
from sb3_psgail.adversarial.discriminator_interface import check_discriminator_class, check_discriminator_instance
from sb3_psgail.adversarial.inputs import (
    _check_model_zip,
    _has_monitor,
    demonstration_arrays,
    demonstration_segment_starts,
    demonstration_sequences,
    renamed_model_zip,
    unwrap_driving_env,
)
from sb3_psgail.adversarial.diagnostics import action_statistics, discriminator_action_sensitivity
from sb3_psgail.adversarial.presets import apply_preset
from sb3_psgail.adversarial.reward_wrapper import VecDiscriminatorReward, WrappedRewardCallback
from sb3_psgail.adversarial.sequences import check_sequence_options, expert_window_indices, rollout_windows
from sb3_psgail.common.normalization import ExpertNormalizedExtractor, expert_statistics
from sb3_psgail.sim.config import DynamicsConfig
from sb3_psgail.trpo_recurrent import RecurrentTRPO

SelfAdversarialTrainer = TypeVar("SelfAdversarialTrainer", bound="AdversarialTrainer")


#: The value fit's minibatch of the adversarial trainers (RecurrentTRPO's is contrib's 128): an eighth of the Adam
#: steps, and as good drivers or better at an equal CPU budget (benchmarks page). Saved models keep their own.
DEFAULT_VALUE_BATCH_SIZE = 1000


def _accepts_squash(policy: str | type) -> bool:
    """Whether the policy (an alias of RecurrentTRPO or a class) is the GRU policy, which has ``squash_actions``."""
    from sb3_psgail.common.recurrent.policies import GruActorCriticPolicy

    cls = RecurrentTRPO.policy_aliases.get(policy) if isinstance(policy, str) else policy
    return isinstance(cls, type) and issubclass(cls, GruActorCriticPolicy)


class AdversarialTrainer(RecurrentTRPO):
    """Adversarial imitation with a recurrent TRPO generator and a WGAN-GP discriminator (see the module docstring).

    Paper: https://arxiv.org/abs/1803.01044 (PS-GAIL); https://arxiv.org/abs/1606.03476 (GAIL)
    Code: the original is sisl/ngsim_env (rllab + TensorFlow); the loop follows imitation's ``AdversarialTrainer``.

    :param policy: the policy (``"MlpGruPolicy"`` or a class); ``policy_kwargs={"squash_actions": True}`` gives a
        tanh-squashed Gaussian, whose mean cannot leave the action range
    :param env: a :class:`~sb3_psgail.envs.DrivingVecEnv` (or a multi-process one); it is wrapped in ``VecMonitor``
        and :class:`VecDiscriminatorReward` here, so pass it unwrapped
    :param demonstrations: expert pairs (see :func:`demonstration_arrays`); may be None only when loading a model
        for prediction (:meth:`set_demonstrations` gives them later)
    :param preset: a name of :data:`~sb3_psgail.adversarial.presets.PRESETS` (``"original"``: the paper's code); its
        arguments apply under the ones given here
    :param discriminator_class: the discriminator: :class:`WGANGPDiscriminator` (default), a subclass, or any ``nn.Module``
        with its
        interface (:func:`~sb3_psgail.adversarial.discriminator_interface.check_discriminator_class`); built as
        ``discriminator_class(obs_dim, act_dim, **discriminator_kwargs)`` and saved with the model (cloudpickled as SB3 saves
        the policy class: an importable class by reference)
    :param discriminator_kwargs: keyword arguments of ``discriminator_class`` (net_arch, dropout, ...)
    :param discriminator_trainer_kwargs: keyword arguments of :class:`DiscriminatorTrainer` (n_epochs, batch_size, gp_weight,
        optimizer_class, optimizer_kwargs, n_replay_iterations, ...)
    :param reward_kwargs: keyword arguments of :class:`VecDiscriminatorReward` (normalize_reward, clip_reward,
        env_reward_weight: how much of the env's own penalty reward to add, i.e. reward augmentation)
    :param normalize_observations: z-score the policy's input with the expert statistics (inside the policy)
    :param discriminator_action: which action the discriminator scores and trains on: ``"applied"`` (default), the one the env
        applies (squashed, or clipped to the bounds), or ``"sampled"``, the raw Gaussian sample as the original code
        did (the env still clips it; the GRU policy then defaults to ``squash_actions=False``); with a clipped
        Gaussian, ``"applied"`` has a dead zone beyond the bounds where the score, hence the reward, no longer
        depends on the mean. With the GRU policy, ``policy_kwargs["squash_actions"]`` defaults to True here
    :param discriminator_obs_normalization: ``"policy"`` (default): the policy's observations are z-scored for the
        discriminator
        with the statistics of the policy's previous rollout (expert ones keep the expert statistics), as the
        original's normalised env did; ``"expert"``: every observation is z-scored with the expert statistics
    :param discriminator_normalize_actions: z-score the actions in the discriminator's input with the expert statistics
        (default
        True), so that the two action inputs weigh like the ``NUM_FEATURES`` observation features
    :param discriminator_sequence_length: L, how many of a vehicle's last (observation, action) pairs the discriminator
        scores at once: 1 (default) scores the pair alone, as PS-GAIL; L > 1 scores the window of the last L pairs of
        the vehicle's episode ending at step t (a GRU over the window, then the MLP head: ``sequence_length`` of
        :class:`WGANGPDiscriminator`), and that score is the reward of step t. Expert windows are L consecutive pairs of
        one track; a window never crosses an episode start, a track's start or a gap in its frames, and is padded at
        the front with the segment's first pair, for both (:mod:`~sb3_psgail.adversarial.sequences`). Needs the
        demonstrations as tracks, and the discriminator is trained through autograd (``dropout_rng="pcg64"`` and
        ``compute_dtype="bfloat16"`` are refused)
    :param bc_epochs: epochs of behaviour cloning of the policy on the demonstrations before the first iteration
        (0: none); see :meth:`pretrain_bc`
    :param bc_kwargs: more keyword arguments of :func:`~sb3_psgail.adversarial.bc.behavior_clone`
    :param log_diagnostics: record the ``diag/`` statistics of :mod:`~sb3_psgail.adversarial.diagnostics` every
        iteration
    :param kwargs: keyword arguments of :class:`RecurrentTRPO` (n_steps, gamma, target_kl, ...); its ``batch_size``
        (the value fit's minibatch) defaults to :data:`DEFAULT_VALUE_BATCH_SIZE` here, not to RecurrentTRPO's 128
    """

    #: agents per scene this variant forces on the env (None: whatever the env or the curriculum says)
    fixed_agents_per_scene: ClassVar[int | None] = None

    def __init__(
        self,
        policy: str | type,
        env: GymEnv | None,
        demonstrations: Any = None,
        *,
        preset: str | None = None,
        discriminator_class: type[WGANGPDiscriminator] | None = None,
        discriminator_kwargs: dict[str, Any] | None = None,
        discriminator_trainer_kwargs: dict[str, Any] | None = None,
        reward_kwargs: dict[str, Any] | None = None,
        normalize_observations: bool = True,
        discriminator_action: str | None = None,
        discriminator_obs_normalization: str | None = None,
        discriminator_normalize_actions: bool | None = None,
        discriminator_sequence_length: int = 1,
        bc_epochs: int = 0,
        bc_kwargs: dict[str, Any] | None = None,
        log_diagnostics: bool = True,
        _init_setup_model: bool = True,
        **kwargs: Any,
    ) -> None:
        given = {
            "discriminator_kwargs": discriminator_kwargs,
            "discriminator_trainer_kwargs": discriminator_trainer_kwargs,
            "reward_kwargs": reward_kwargs,
            "discriminator_action": discriminator_action,
            "discriminator_obs_normalization": discriminator_obs_normalization,
            "discriminator_normalize_actions": discriminator_normalize_actions,
            **kwargs,
        }
        settings = apply_preset(preset, {k: v for k, v in given.items() if v is not None})
        self.preset = preset
        self.discriminator_class = check_discriminator_class(
            WGANGPDiscriminator if discriminator_class is None else discriminator_class
        )
        self.discriminator_kwargs = dict(settings.pop("discriminator_kwargs", None) or {})
        self.discriminator_trainer_kwargs = dict(settings.pop("discriminator_trainer_kwargs", None) or {})
        # recorded, so that a saved model keeps its epochs whatever later versions take by default
        self.discriminator_trainer_kwargs.setdefault("n_epochs", DEFAULT_N_EPOCHS)
        self.reward_kwargs = dict(settings.pop("reward_kwargs", None) or {})
        # Defaults chosen by the realism ablation (benchmarks/results/ablation_realism/): a squashed policy, z-scored
        # discriminator actions and self-normalised policy observations end the saturation together, none of them alone.
        self.discriminator_action = settings.pop("discriminator_action", "applied")
        self.discriminator_obs_normalization = settings.pop("discriminator_obs_normalization", "policy")
        self.discriminator_normalize_actions = bool(settings.pop("discriminator_normalize_actions", True))
        self.discriminator_sequence_length = check_sequence_options(
            discriminator_sequence_length, discriminator_kwargs=self.discriminator_kwargs, reward_kwargs=self.reward_kwargs
        )
        kwargs = settings
        kwargs.setdefault("batch_size", DEFAULT_VALUE_BATCH_SIZE)
        if _accepts_squash(policy):
            policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
            # the raw sample is what "sampled" scores, so its policy clips (the original's Gaussian) unless told otherwise
            policy_kwargs.setdefault("squash_actions", self.discriminator_action == "applied")
            kwargs["policy_kwargs"] = policy_kwargs
        if self.discriminator_action not in ("applied", "sampled"):
            raise ValueError(f"discriminator_action must be 'applied' or 'sampled', got {self.discriminator_action!r}")
        if self.discriminator_obs_normalization not in ("expert", "policy"):
            raise ValueError(
                f"discriminator_obs_normalization must be 'expert' or 'policy', got {self.discriminator_obs_normalization!r}"
            )
        if self.discriminator_action == "sampled" and (kwargs.get("policy_kwargs") or {}).get("squash_actions", False):
            raise ValueError(
                "discriminator_action='sampled' with squash_actions=True: the env applies tanh of the sample, so the "
                "discriminator "
                "would score a different action than the one driven; use discriminator_action='applied'"
            )
        if bc_epochs < 0:
            raise ValueError(f"bc_epochs must be >= 0, got {bc_epochs}")
        # the wrapper scores what the env receives: the applied action, or the raw sample (passed on unclipped)
        self.reward_kwargs.setdefault("clip_actions", self.discriminator_action == "applied")
        self.normalize_observations = normalize_observations
        self.bc_epochs = bc_epochs
        self.bc_kwargs = dict(bc_kwargs or {})
        self.log_diagnostics = log_diagnostics
        self._bc_done = False
        self._expert_sequences: list[tuple[np.ndarray, np.ndarray]] | None = None
        #: (N,) True where an expert row starts a run of consecutive pairs (None: no track structure)
        self._expert_starts: np.ndarray | None = None
        #: the reward wrapper's window history at the start of the current rollout (sequence length > 1)
        self._rollout_window_history: tuple[np.ndarray, np.ndarray] | None = None
        #: (mean, std) of the policy's observations of the last rollout, for discriminator_obs_normalization="policy"
        self._policy_obs_stats: tuple[np.ndarray, np.ndarray] | None = None
        self._diag_expert: tuple[np.ndarray, np.ndarray] | None = None
        self._expert_action_stats: dict[str, float] = {}
        self.n_iterations = 0
        #: the env's agents_per_scene when the model was last saved (the env owns the setting; restored on load)
        self._saved_agents_per_scene: int | str | None = None
        self._reward_wrapper_state: dict[str, float] | None = None
        self._expert: tuple[np.ndarray, np.ndarray] | None = None
        self.discriminator_trainer: DiscriminatorTrainer | None = None
        if env is not None:
            # only monitored here: the reward wrapper is built in _setup_model, from the settings load() restores first
            env = self._prepare_driving_env(env)
        if demonstrations is not None:
            self._expert = demonstration_arrays(demonstrations)
            self._expert_sequences = demonstration_sequences(demonstrations)
            self._expert_starts = demonstration_segment_starts(demonstrations)
            if env is not None:
                self._check_expert_shapes(env)
            if normalize_observations:
                mean, std = expert_statistics(self._expert[0])
                policy_kwargs = dict(kwargs.pop("policy_kwargs", None) or {})
                policy_kwargs.setdefault("features_extractor_class", ExpertNormalizedExtractor)
                policy_kwargs.setdefault("features_extractor_kwargs", {"mean": mean, "std": std})
                kwargs["policy_kwargs"] = policy_kwargs
        elif _init_setup_model:
            raise ValueError(f"{type(self).__name__} needs demonstrations to train (pass demonstrations=...)")
        super().__init__(policy, env, _init_setup_model=False, **kwargs)  # type: ignore[arg-type]
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------------------------------------------------------
    def _prepare_driving_env(self, env: GymEnv) -> VecEnv:
        """The driving env in VecMonitor, with this variant's agents per scene (a reward wrapper on it is removed)."""
        if isinstance(env, VecDiscriminatorReward):
            env = env.venv
        if not isinstance(env, VecEnv):
            raise ValueError(f"{type(self).__name__} needs a DrivingVecEnv, got {type(env).__name__}")
        driving = unwrap_driving_env(env)
        if self.fixed_agents_per_scene is not None:
            driving.set_agents_per_scene(self.fixed_agents_per_scene)
        return env if _has_monitor(env) else VecMonitor(env)

    def _wrap_driving_env(self, env: GymEnv) -> VecDiscriminatorReward:
        """Wrap a driving env in VecMonitor and the discriminator reward (an already wrapped one is re-wrapped from its
        base)."""
        wrapper = VecDiscriminatorReward(
            self._prepare_driving_env(env),
            self._discriminator_scores,
            **self.reward_kwargs,
            **self._sequence_kwargs(),
        )
        if self._reward_wrapper_state is not None:
            wrapper.set_state(self._reward_wrapper_state)
        return wrapper

    def _sequence_kwargs(self) -> dict[str, Any]:
        """``sequence_length`` for the components when the discriminator scores windows (nothing at 1, so that a
        discriminator class without the argument still works)."""
        length = getattr(self, "discriminator_sequence_length", 1)  # zips saved before the option
        return {"sequence_length": length} if length > 1 else {}

    def _check_expert_shapes(self, env: VecEnv) -> None:
        assert self._expert is not None
        obs, acts = self._expert
        if not isinstance(env.observation_space, spaces.Box) or obs.shape[1:] != env.observation_space.shape:
            raise ValueError(
                f"demonstration observations have shape {obs.shape[1:]}, the env's are {env.observation_space.shape}"
            )
        if not isinstance(env.action_space, spaces.Box) or acts.shape[1:] != env.action_space.shape:
            raise ValueError(f"demonstration actions have shape {acts.shape[1:]}, the env's are {env.action_space.shape}")
        low, high = env.action_space.low, env.action_space.high
        outside = (acts < low - 1e-6) | (acts > high + 1e-6)
        if outside.any():
            row, col = np.argwhere(outside)[0]
            raise ValueError(
                f"demonstration action {acts[row, col]} (row {row}) is outside the action space [{low[col]}, {high[col]}]"
            )

    def _setup_model(self) -> None:
        super()._setup_model()
        assert isinstance(self.observation_space, spaces.Box) and isinstance(self.action_space, spaces.Box)
        # SB3's load() builds the model with default arguments, restores the saved attributes and only then calls
        # _setup_model: everything built from a setting is built here, so that a loaded model has the saved ones.
        legacy = self.__dict__.pop("agents_per_scene", None)  # zips of 0.1.0 kept the model's own copy
        if self._saved_agents_per_scene is None:
            self._saved_agents_per_scene = legacy
        if self.env is not None:
            self.env = self._wrap_driving_env(self.env)
            if self._saved_agents_per_scene is not None and self.fixed_agents_per_scene is None:
                unwrap_driving_env(self.env).set_agents_per_scene(self._saved_agents_per_scene)
        if "n_epochs" not in self.discriminator_trainer_kwargs:  # a zip of a version that did not record it
            self.discriminator_trainer_kwargs["n_epochs"] = LEGACY_DEFAULT_N_EPOCHS
        discriminator_class = check_discriminator_class(self.discriminator_class)
        discriminator = discriminator_class(
            self.observation_space.shape[0], self.action_space.shape[0], **self.discriminator_kwargs, **self._sequence_kwargs()
        )
        check_discriminator_instance(
            discriminator,
            discriminator_class,
            self.observation_space.shape[0],
            self.action_space.shape[0],
            self.discriminator_sequence_length,
        )
        self.discriminator = discriminator.to(self.device)
        opt_class = self.discriminator_trainer_kwargs.get("optimizer_class", th.optim.Adam)
        # lr 4e-4 and, for Adam, the multi-tensor step (bitwise the per-tensor one on CPU, fewer kernel launches)
        opt_kwargs = discriminator_optimizer_kwargs(opt_class, self.discriminator_trainer_kwargs.get("optimizer_kwargs"))
        self.discriminator_optimizer = opt_class(self.discriminator.parameters(), **opt_kwargs)
        if self._expert is not None:
            self._build_discriminator_trainer(fit_normalization=True)

    def _build_discriminator_trainer(self, fit_normalization: bool) -> None:
        assert self._expert is not None
        obs, acts = self._expert
        expert_windows = self._expert_windows()
        window_kwargs: dict[str, Any] = {} if expert_windows is None else {"expert_windows": expert_windows}
        if fit_normalization:
            self.discriminator.fit_input_normalization(obs, acts, normalize_actions=self.discriminator_normalize_actions)
        self.discriminator_trainer = DiscriminatorTrainer(
            self.discriminator,
            obs,
            acts,
            # with discriminator_action="sampled" the policy's samples reach the discriminator unclipped
            action_space=self.action_space
            if isinstance(self.action_space, spaces.Box) and self.discriminator_action == "applied"
            else None,
            device=self.device,
            seed=self.seed,
            **self.discriminator_trainer_kwargs,
            **window_kwargs,
        )
        # one optimizer object (built alike), saved with the model, whatever the trainer's life
        self.discriminator_trainer.optimizer = self.discriminator_optimizer

    def _expert_windows(self) -> np.ndarray | None:
        """(N, L) row indices of the expert windows, one ending at each expert pair (None for single pairs)."""
        length = self.discriminator_sequence_length
        return None if length == 1 else expert_window_indices(self._expert_starts, length)

    def set_demonstrations(self, demonstrations: Any) -> None:
        """Give (or replace) the expert data, e.g. after :meth:`load`; the discriminator's input normalisation is kept.

        :param demonstrations: see :func:`demonstration_arrays`
        """
        self._expert = demonstration_arrays(demonstrations)
        self._expert_sequences = demonstration_sequences(demonstrations)
        self._expert_starts = demonstration_segment_starts(demonstrations)
        self._diag_expert = None
        if self.env is not None:
            self._check_expert_shapes(self.env)
        self._build_discriminator_trainer(fit_normalization=False)

    def pretrain_bc(self, n_epochs: int | None = None, **bc_kwargs: Any) -> BCResult:
        """Behaviour-clone the policy on the demonstrations' tracks (see :func:`~sb3_psgail.adversarial.bc.behavior_clone`).

        ``learn`` calls it once before the first iteration when ``bc_epochs > 0``; calling it directly gives a BC
        model (the policy as an evaluated method of its own).

        :param n_epochs: epochs (default ``bc_epochs``, or 10 when that is 0)
        :param bc_kwargs: overrides of ``bc_kwargs`` (seq_len, batch_size, learning_rate, l2_weight)
        :return: the losses
        """
        if self._expert_sequences is None:
            raise ValueError(
                "behaviour cloning needs the demonstrations as tracks (Demonstration or imitation Trajectory objects); "
                "an (observations, actions) pair of arrays has no time order"
            )
        epochs = n_epochs if n_epochs is not None else (self.bc_epochs or 10)
        options = {"seed": self.seed, **self.bc_kwargs, **bc_kwargs}
        logger = self._logger if hasattr(self, "_logger") else None
        result = behavior_clone(self.policy, self._expert_sequences, n_epochs=epochs, logger=logger, **options)
        self._bc_done = True
        return result

    def _discriminator_scores(self, obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        """Discriminator scores (expert is high) of the policy's observation-action pairs; the reward before normalisation."""
        return self.discriminator.predict_scores(self._policy_obs_for_discriminator(obs), acts)

    def _policy_obs_for_discriminator(self, obs: np.ndarray) -> np.ndarray:
        """The policy's observations as the discriminator takes them (see ``discriminator_obs_normalization``).

        With ``"policy"`` they are z-scored by the policy's own statistics, then mapped back through the expert
        statistics, so that the discriminator's fixed expert normalisation turns them into those z-scores.
        """
        if self.discriminator_obs_normalization != "policy" or self._policy_obs_stats is None:
            return obs
        mean, std = self._policy_obs_stats
        dim = self.discriminator.observation_dim
        expert_mean = self.discriminator.input_mean[:dim].cpu().numpy()
        expert_std = self.discriminator.input_std[:dim].cpu().numpy()
        return ((obs - mean) / std * expert_std + expert_mean).astype(np.float32)

    def _update_policy_obs_stats(self, obs: np.ndarray) -> None:
        """Statistics of this rollout's observations, for the next rollout's scoring (constant features: centred only)."""
        mean, std = obs.mean(axis=0), obs.std(axis=0)
        std[std < 1e-6] = 1.0
        self._policy_obs_stats = (mean.astype(np.float64), std.astype(np.float64))

    def _env_actions(self, actions: np.ndarray) -> np.ndarray:
        # "sampled": the raw sample goes on, so that the discriminator reward scores it; the driving env clips it itself
        if self.discriminator_action == "sampled":
            return actions
        return super()._env_actions(actions)

    @property
    def agents_per_scene(self) -> int | str | None:
        """Vehicles controlled per scene instance: the training env's setting, read-only (the env owns it; change it
        with ``env.set_agents_per_scene``). Without an env, the value saved with the model (None if never saved)."""
        if self.env is not None:
            return unwrap_driving_env(self.env).agents_per_scene  # type: ignore[no-any-return]
        return self._saved_agents_per_scene

    @property
    def reward_wrapper(self) -> VecDiscriminatorReward:
        """The discriminator reward wrapper around the training env."""
        env = self.env
        while env is not None and not isinstance(env, VecDiscriminatorReward):
            env = env.venv if isinstance(env, VecEnvWrapper) else None
        if env is None:
            raise RuntimeError("the model has no env; use set_env()")
        return env

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Use another DrivingVecEnv (same number of slots); it is wrapped like the constructor's env."""
        super().set_env(self._wrap_driving_env(env), force_reset=force_reset)

    # ------------------------------------------------------------------------------------------------------------------
    def _setup_learn(self, total_timesteps: int, callback: MaybeCallback = None, *args: Any, **kwargs: Any) -> Any:
        if self.discriminator_trainer is None:
            raise ValueError(f"{type(self).__name__} has no demonstrations: call set_demonstrations() before learn()")
        if self.env is None:
            raise ValueError("the model has no env; use set_env()")
        callbacks: list[BaseCallback] = [WrappedRewardCallback(self.reward_wrapper)]
        extra = self._extra_callbacks()
        callbacks.extend(extra)
        if callback is not None:
            # as SB3's _init_callback: a list becomes a CallbackList, a function a ConvertCallback
            if isinstance(callback, list):
                callback = CallbackList(callback)
            callbacks.append(callback if isinstance(callback, BaseCallback) else ConvertCallback(callback))
        total, cb = super()._setup_learn(total_timesteps, CallbackList(callbacks), *args, **kwargs)
        self.discriminator_trainer.set_logger(self.logger)
        if self.bc_epochs > 0 and not self._bc_done:
            self.pretrain_bc()
        return total, cb

    def collect_rollouts(self, env: VecEnv, callback: BaseCallback, rollout_buffer: Any, n_rollout_steps: int) -> bool:
        """Collect a rollout (see :class:`RecurrentTRPO`); with windows, first take each slot's last pairs before it, the
        history that the windows of the rollout's first steps reach back to."""
        if self.discriminator_sequence_length > 1:
            self._rollout_window_history = self.reward_wrapper.window_history()
        return super().collect_rollouts(env, callback, rollout_buffer, n_rollout_steps)

    def _policy_windows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The rows and windows of the last rollout, as the reward wrapper scored them (raw observations, scored
        actions).

        :return: obs rows ((L - 1 + n_steps) * n_envs, obs_dim), act rows, and windows (n_steps * n_envs, L) as row
            indices, step-major like the rollout buffer's flat arrays
        """
        if self._rollout_window_history is None:
            raise RuntimeError("no rollout was collected with windows (collect_rollouts takes the history)")
        buf = self.rollout_buffer
        raw = buf.actions.reshape(-1, buf.actions.shape[-1])  # (n_steps, n_envs, a) -> (n_steps * n_envs, a)
        scored = raw if self.discriminator_action == "sampled" else self._env_actions(raw)
        history_obs, history_acts = self._rollout_window_history
        return rollout_windows(
            history_obs,
            history_acts,
            buf.observations,
            np.asarray(scored, dtype=np.float32).reshape(buf.actions.shape),
            buf.episode_starts,
        )

    def _extra_callbacks(self) -> list[BaseCallback]:
        """Callbacks a variant always runs (PS-GAIL's curriculum)."""
        return []

    def train(self) -> None:
        """Train the discriminator on this iteration's policy samples, then make the trust-region step."""
        assert self.discriminator_trainer is not None
        buf = self.rollout_buffer
        obs = buf.observations.reshape(-1, buf.observations.shape[-1])  # (n_steps, n_envs, d) -> (n_steps * n_envs, d)
        raw_acts = buf.actions.reshape(-1, buf.actions.shape[-1])
        # the discriminator learns on the pairs the reward wrapper scored during this rollout
        acts = raw_acts if self.discriminator_action == "sampled" else self._env_actions(raw_acts)
        try:
            if self.discriminator_sequence_length == 1:
                self.discriminator_trainer.train(self._policy_obs_for_discriminator(obs), acts)
            else:
                # the windows the wrapper scored during this rollout, the ones reaching into the previous rollout included
                rows_obs, rows_acts, windows = self._policy_windows()
                self.discriminator_trainer.train(self._policy_obs_for_discriminator(rows_obs), rows_acts, windows)
        except FloatingPointError as exc:
            raise FloatingPointError(
                f"{exc} (iteration {self.n_iterations}): training stopped before the policy step; nothing was saved, "
                "so the last checkpoint on disk is intact"
            ) from exc
        if self.log_diagnostics:
            self._record_diagnostics(acts, raw_acts)
        if self.discriminator_obs_normalization == "policy":
            self._update_policy_obs_stats(obs)
        super().train()
        for name in ("train/policy_objective", "train/value_loss"):
            value = self.logger.name_to_value.get(name)
            if value is not None and not np.isfinite(value):
                raise FloatingPointError(
                    f"{name} is {value} at iteration {self.n_iterations}: training stopped, nothing was saved "
                    "(the last checkpoint on disk is intact)"
                )
        if not all(th.isfinite(p).all() for p in self.policy.parameters()):
            raise FloatingPointError(f"policy parameters became non-finite at iteration {self.n_iterations}: training stopped")
        self.n_iterations += 1
        self.logger.record("train/n_iterations", self.n_iterations, exclude="tensorboard")

    def _record_diagnostics(self, scored: np.ndarray, raw_acts: np.ndarray) -> None:
        """Log the saturation, magnitude and discriminator-sensitivity statistics of this iteration (``diag/``).

        :param scored: the actions the discriminator scored (squashed or clipped; raw with ``discriminator_action="sampled"``):
            ``action_statistics`` clips them to [-1, 1], which is what the env drove with in every case
        :param raw_acts: the policy's samples
        """
        assert self._expert is not None
        driving = unwrap_driving_env(self.env) if self.env is not None else None
        cfg = getattr(getattr(driving, "sim", None), "dynamics_config", None) or DynamicsConfig()
        accel_bound, turn_bound = float(cfg.accel_bounds[1]), float(cfg.turn_rate_bounds[1])
        stats = action_statistics(scored, raw_acts, accel_bound, turn_bound)
        if self._diag_expert is None:
            rng = np.random.default_rng(0)
            idx = rng.choice(len(self._expert[0]), size=min(256, len(self._expert[0])), replace=False)
            windows = self._expert_windows()
            rows = idx if windows is None else windows[idx]  # (256,) pairs, or (256, L) windows
            self._diag_expert = (self._expert[0][rows], self._expert[1][rows])
            self._expert_action_stats = action_statistics(self._expert[1], self._expert[1], accel_bound, turn_bound)
        stats["diag/expert_mean_abs_accel"] = self._expert_action_stats["diag/mean_abs_accel"]
        stats["diag/expert_mean_abs_turn_rate"] = self._expert_action_stats["diag/mean_abs_turn_rate"]
        stats["diag/disc_accel_sensitivity"] = discriminator_action_sensitivity(
            self.discriminator.predict_scores, *self._diag_expert
        )
        log_std = getattr(self.policy, "log_std", None)
        if isinstance(log_std, th.Tensor) and log_std.numel() >= 2:
            std = log_std.detach().exp().cpu().numpy()
            stats["diag/action_std_accel"], stats["diag/action_std_turn"] = float(std[0]), float(std[1])
        for key, value in stats.items():
            self.logger.record(key, value)

    # ------------------------------------------------------------------------------------------------------------------
    def _excluded_save_params(self) -> list[str]:
        # expert data and the trainer (which holds it) are never pickled, nor the modules saved as state dicts
        return [
            *super()._excluded_save_params(),
            "_expert",
            "_expert_sequences",
            "_expert_starts",
            "_rollout_window_history",
            "_diag_expert",
            "discriminator_trainer",
            "discriminator",
            "discriminator_optimizer",
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        state_dicts, tensors = super()._get_torch_save_params()
        return [*state_dicts, "discriminator", "discriminator_optimizer"], tensors

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save policy, discriminator, their optimizers, the reward normaliser and the curriculum position, atomically.

        The zip is written to a temporary file in the same folder and renamed over ``path``, so an interrupted save
        never leaves a truncated model behind (a file object is written as it is, as SB3 does). Expert data is not
        saved (give it again to :meth:`load`).

        :param path: where to save (".zip" is added when missing, as SB3 does), or a binary file object
        :param exclude: names of parameters that should be excluded in addition to the default ones
        :param include: names of parameters that might be excluded but should be included anyway
        """
        if self.env is not None:
            self._reward_wrapper_state = self.reward_wrapper.get_state()
            self._saved_agents_per_scene = unwrap_driving_env(self.env).agents_per_scene
        if not isinstance(path, str | os.PathLike):
            super().save(path, exclude=exclude, include=include)
            return
        target = os.fspath(path)
        if not target.endswith(".zip"):
            target += ".zip"
        folder = os.path.dirname(os.path.abspath(target))
        os.makedirs(folder, exist_ok=True)
        # unique to this process (two processes saving to one folder never share it), created by open(), so the zip
        # gets the umask's mode (mkstemp's was 0600); a killed save's leftover is removed by the next save
        remove_stale_partials(target)
        tmp = os.fspath(partial_path(target))
        try:
            super().save(tmp, exclude=exclude, include=include)
            os.replace(tmp, target)
        finally:
            if os.path.exists(tmp):
                os.remove(tmp)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfAdversarialTrainer],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        *,
        demonstrations: Any = None,
        **kwargs: Any,
    ) -> SelfAdversarialTrainer:
        """Load a saved model; with ``demonstrations`` it can go on training where it stopped.

        The arguments are SB3's, in its order; ``demonstrations`` comes by keyword.

        :param path: the saved zip, or a binary file object
        :param env: a DrivingVecEnv to continue on (same number of slots)
        :param device: torch device
        :param custom_objects: objects to use instead of the saved ones (as in SB3)
        :param print_system_info: print the saved and the current system info
        :param force_reset: reset the env before training (as in SB3)
        :param demonstrations: the expert data (not stored in the zip)
        :param kwargs: attributes to change on the loaded model (as in SB3)
        :raises FileNotFoundError: there is no such file
        :raises ValueError: the file is not a readable model zip, or holds another algorithm's model
        """
        _check_model_zip(path, cls)
        model = super().load(
            renamed_model_zip(os.fspath(path)) if isinstance(path, str | os.PathLike) else path,  # type: ignore[arg-type]
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
        if demonstrations is not None:
            model.set_demonstrations(demonstrations)
        return model


__all__ = ["AdversarialTrainer"]
