"""Trust Region Policy Optimization with a recurrent (GRU) policy.

The recurrent helpers it uses live in :mod:`sb3_psgail.common.recurrent` (``parameters``, ``sequences``,
``buffers``).
"""

import copy
import io
import os
import pathlib
import warnings
from collections.abc import Iterable
from functools import partial
from typing import Any, ClassVar, NamedTuple, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from sb3_contrib.common.recurrent.type_aliases import RecurrentRolloutBufferSamples, RNNStates
from sb3_contrib.common.utils import conjugate_gradient_solver, flat_grad
from stable_baselines3.common.buffers import RolloutBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.distributions import Distribution, kl_divergence
from stable_baselines3.common.on_policy_algorithm import OnPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback, Schedule
from stable_baselines3.common.utils import explained_variance
from stable_baselines3.common.vec_env import VecEnv
from torch import nn

from sb3_psgail.common.model_zip import read_model_data, saved_class_name
from sb3_psgail.common.observation_config import check_observation_config, observation_config_of
from sb3_psgail.common.rng import make_generator, seeded_from
from sb3_psgail.common.recurrent.buffers import RecurrentSequenceRolloutBuffer
from sb3_psgail.common.recurrent.parameters import actor_parameters, assign_flat_, check_parameter_split, critic_parameters
from sb3_psgail.common.recurrent.sequences import as_obs_tensor, every_kth_sequence, masked_mean, state_pair
from sb3_psgail.trpo_recurrent.policies import MlpGruPolicy

SelfRecurrentTRPO = TypeVar("SelfRecurrentTRPO", bound="RecurrentTRPO")

#: stream number of the generator of train() (see sb3_psgail.common.rng.make_generator)
_TRAIN_STREAM = 0x7472706F


class LineSearchResult(NamedTuple):
    """Outcome of one trust-region step (all Python scalars, ready for the logger)."""

    policy_objective: float
    """Masked mean surrogate after the step (before it, when the step was rejected)."""
    kl_divergence: float
    """Masked mean KL(old || new) of the accepted step; 0.0 when rejected."""
    is_success: bool
    """Whether a step size satisfied both the improvement and the KL conditions."""
    surrogate_gain: float
    """Surrogate after minus surrogate before; 0.0 when rejected."""
    n_steps_tried: int
    """Number of step sizes evaluated (1: the full natural-gradient step was accepted; 0: no positive curvature)."""


class RecurrentTRPO(OnPolicyAlgorithm):
    """
    Trust Region Policy Optimization (TRPO) with a recurrent policy (GRU by default).

    Paper: https://arxiv.org/abs/1502.05477 (TRPO); used with a GRU policy as the generator of PS-GAIL
    (Bhattacharyya et al., "Multi-Agent Imitation Learning for Driving Simulation", IROS 2018)
    Code: written for sb3-psgail after sb3-contrib's ``TRPO`` and ``RecurrentPPO`` (whose buffers, ``RNNStates``,
    recurrent policy, ``conjugate_gradient_solver`` and ``flat_grad`` it reuses); the defaults follow the original
    rllab-based code of PS-GAIL (sisl/ngsim_env).

    Each ``train()`` makes one natural-gradient step on the whole rollout, taken as one sequence per env slot
    (hidden states start from those stored during collection and reset at episode starts), then fits the value
    function. With advantages :math:`\\hat A` and :math:`r_t(\\theta) = \\pi_\\theta(a_t|h_t) / \\pi_{old}(a_t|h_t)`,

    .. math::

        \\max_\\theta \\; L(\\theta) = \\mathbb{E}_t[r_t(\\theta) \\hat A_t] \\quad \\text{s.t.} \\quad
        \\bar D_{KL}(\\theta) = \\mathbb{E}_t[D_{KL}(\\pi_{old}(\\cdot|h_t) \\,\\|\\, \\pi_\\theta(\\cdot|h_t))] < \\delta

    where both expectations are masked means over real (unpadded) steps, and the KL of a diagonal Gaussian is summed
    over action dimensions (the KL of the joint action distribution; contrib's TRPO averages it over dimensions).
    The direction :math:`s \\approx (F + \\lambda I)^{-1} g` comes from ``cg_max_steps`` conjugate-gradient
    iterations, with :math:`F v` the Hessian-vector product of :math:`\\bar D_{KL}` at :math:`\\theta_{old}` (the
    Fisher-vector product) and :math:`g = \\nabla L`. The full step is :math:`\\sqrt{2\\delta / s^T (F+\\lambda I) s}\\,s`;
    the backtracking line search shrinks it until :math:`L` improves and :math:`\\bar D_{KL} < \\delta`, and restores
    the parameters if no step size passes.

    :param policy: The policy model to use (``"MlpGruPolicy"`` or a ``RecurrentActorCriticPolicy`` subclass)
    :param env: The environment to learn from (if registered in Gym, can be str). Any VecEnv with a Box (or
        Discrete) action space and a non-Dict observation space; one env slot per agent works for many slots
    :param learning_rate: Learning rate of the value function's optimizer (Adam), float or schedule
    :param n_steps: Steps collected per env slot per update; the batch is ``n_steps * n_envs`` (with 100 slots the
        default gives the original's 10 000 observation-action pairs)
    :param batch_size: Minibatch size (in steps) of the value-function fit
    :param rollout_buffer_class: Rollout buffer class to use: :class:`RecurrentSequenceRolloutBuffer` (default, when
        None) or a subclass, since :meth:`train` takes the whole rollout as one sequence per env slot
    :param rollout_buffer_kwargs: Keyword arguments to pass to the rollout buffer on creation
    :param gamma: Discount factor (0.95 in the original code)
    :param gae_lambda: GAE factor (1.0 in the original code, i.e. Monte-Carlo returns minus the baseline)
    :param cg_max_steps: Conjugate-gradient iterations (10, as in the original code)
    :param cg_damping: Damping added to the Fisher matrix. Contrib's default 0.1; the original rllab optimizer used
        ``reg_coeff=1e-5``
    :param line_search_shrinking_factor: Step-size reduction per backtracking step (``theta + alpha^i * step``)
    :param line_search_max_iter: Maximum number of step sizes tried (contrib's 10; the original code allowed 50)
    :param n_critic_updates: Passes over the batch of the value-function fit per update
    :param normalize_advantage: Whether to normalize the advantages (masked mean and std)
    :param target_kl: Trust-region size: mean KL allowed per update. The code of the paper used 0.01 (default);
        the paper text says 0.1
    :param fisher_sub_sampling_factor: Estimate the Fisher matrix (the conjugate-gradient products) on every k-th
        env slot's sequence only, which makes those products about k times cheaper for many slots; the gradient and the
        line search always use the whole batch (Schulman's thesis, pp. 40-42; rllab's ``subsample_factor``).
        1 (default, as in the original code) uses every sequence
    :param stats_window_size: Window size for the rollout logging (episodes)
    :param tensorboard_log: The log location for tensorboard (if None, no logging)
    :param policy_kwargs: Additional arguments passed to the policy on creation
    :param verbose: The verbosity level: 0 no output, 1 info, 2 debug
    :param seed: Seed for the pseudo random generators
    :param device: Device (cpu, cuda, ...) on which the code should be run ("auto": CUDA if available)
    :param _init_setup_model: Whether or not to build the network at the creation of the instance
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpGruPolicy": MlpGruPolicy}
    policy: RecurrentActorCriticPolicy
    rollout_buffer: RecurrentSequenceRolloutBuffer

    def __init__(
        self,
        policy: str | type[RecurrentActorCriticPolicy],
        env: GymEnv | str,
        learning_rate: float | Schedule = 1e-3,
        n_steps: int = 100,
        batch_size: int = 128,
        rollout_buffer_class: type[RecurrentSequenceRolloutBuffer] | None = None,
        rollout_buffer_kwargs: dict[str, Any] | None = None,
        gamma: float = 0.95,
        gae_lambda: float = 1.0,
        cg_max_steps: int = 10,
        cg_damping: float = 0.1,
        line_search_shrinking_factor: float = 0.8,
        line_search_max_iter: int = 10,
        n_critic_updates: int = 10,
        normalize_advantage: bool = True,
        target_kl: float = 0.01,
        fisher_sub_sampling_factor: int = 1,
        stats_window_size: int = 100,
        tensorboard_log: str | None = None,
        policy_kwargs: dict[str, Any] | None = None,
        verbose: int = 0,
        seed: int | None = None,
        device: th.device | str = "auto",
        _init_setup_model: bool = True,
    ):
        super().__init__(
            policy,
            env,
            learning_rate=learning_rate,
            n_steps=n_steps,
            gamma=gamma,
            gae_lambda=gae_lambda,
            ent_coef=0.0,  # TRPO has no entropy bonus
            vf_coef=0.0,  # the value function is fitted separately, after the policy step
            max_grad_norm=0.0,  # no gradient clipping: the step size comes from the trust region
            use_sde=False,
            sde_sample_freq=-1,
            rollout_buffer_class=rollout_buffer_class,
            rollout_buffer_kwargs=rollout_buffer_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            policy_kwargs=policy_kwargs,
            verbose=verbose,
            seed=seed,
            device=device,
            _init_setup_model=False,
            supported_action_spaces=(spaces.Box, spaces.Discrete),
        )

        values = {
            "n_steps": n_steps,
            "batch_size": batch_size,
            "cg_max_steps": cg_max_steps,
            "cg_damping": cg_damping,
            "line_search_shrinking_factor": line_search_shrinking_factor,
            "line_search_max_iter": line_search_max_iter,
            "n_critic_updates": n_critic_updates,
            "target_kl": target_kl,
            "fisher_sub_sampling_factor": fisher_sub_sampling_factor,
            "gamma": gamma,
            "gae_lambda": gae_lambda,
        }
        checks = {
            "n_steps >= 1": n_steps >= 1,
            "batch_size >= 1": batch_size >= 1,
            "cg_max_steps >= 1": cg_max_steps >= 1,
            "cg_damping >= 0": cg_damping >= 0,
            "0 < line_search_shrinking_factor < 1": 0 < line_search_shrinking_factor < 1,
            "line_search_max_iter >= 1": line_search_max_iter >= 1,
            "n_critic_updates >= 0": n_critic_updates >= 0,
            "target_kl > 0": target_kl > 0,
            "fisher_sub_sampling_factor >= 1": fisher_sub_sampling_factor >= 1,
            "0 <= gamma <= 1": 0 <= gamma <= 1,
            "0 <= gae_lambda <= 1": 0 <= gae_lambda <= 1,
        }
        failed = [rule for rule, ok in checks.items() if not ok]
        if failed:
            raise ValueError(f"RecurrentTRPO: invalid hyperparameters, expected {failed}; got {values}")
        self.batch_size = batch_size
        self.cg_max_steps = cg_max_steps
        self.cg_damping = cg_damping
        self.line_search_shrinking_factor = line_search_shrinking_factor
        self.line_search_max_iter = line_search_max_iter
        self.n_critic_updates = n_critic_updates
        self.normalize_advantage = normalize_advantage
        self.target_kl = target_kl
        self.fisher_sub_sampling_factor = fisher_sub_sampling_factor
        # GRU hidden state per env slot carried across steps and rollouts, as contrib's (h, c) with c = 0.
        self._last_lstm_states: RNNStates | None = None
        #: the env's observation settings (a driving env's ``ObservationConfig``; None for other envs), saved with the
        #: model and checked against every env it is given later
        self.observation_config: Any = None

        if _init_setup_model:
            self._setup_model()

    def _setup_model(self) -> None:
        if self.env is not None:  # load(): the saved settings against the new env's
            self._take_observation_config(self.env)
        self._setup_lr_schedule()
        self.set_random_seed(self.seed)
        self._train_generator = make_generator(self.seed, _TRAIN_STREAM)
        if isinstance(self.observation_space, spaces.Dict):
            raise ValueError("RecurrentTRPO does not support Dict observation spaces; flatten the observation first")
        self._check_batch_size()

        self.policy = self.policy_class(  # type: ignore[assignment]
            self.observation_space, self.action_space, self.lr_schedule, **self.policy_kwargs
        )
        self.policy = self.policy.to(self.device)
        if not isinstance(self.policy, RecurrentActorCriticPolicy):
            raise ValueError(f"RecurrentTRPO needs a RecurrentActorCriticPolicy subclass, got {type(self.policy).__name__}")
        check_parameter_split(self.policy)

        rnn = self.policy.lstm_actor
        # (n_layers, n_envs, hidden_size); the critic RNN, when there is one, has the same shape (as in contrib)
        state_shape = (rnn.num_layers, self.n_envs, rnn.hidden_size)
        self._last_lstm_states = RNNStates(
            (th.zeros(state_shape, device=self.device), th.zeros(state_shape, device=self.device)),
            (th.zeros(state_shape, device=self.device), th.zeros(state_shape, device=self.device)),
        )
        if self.rollout_buffer_class is None:
            self.rollout_buffer_class = RecurrentSequenceRolloutBuffer
        if not (
            isinstance(self.rollout_buffer_class, type)
            and issubclass(self.rollout_buffer_class, RecurrentSequenceRolloutBuffer)
        ):
            raise TypeError(
                "RecurrentTRPO: rollout_buffer_class must be RecurrentSequenceRolloutBuffer or a subclass (train() takes "
                f"the rollout as one sequence per env slot), got {self.rollout_buffer_class!r}"
            )
        self.rollout_buffer = self.rollout_buffer_class(
            self.n_steps,
            self.observation_space,
            self.action_space,
            (self.n_steps, *state_shape),
            self.device,
            gamma=self.gamma,
            gae_lambda=self.gae_lambda,
            n_envs=self.n_envs,
            **self.rollout_buffer_kwargs,
        )

    def _take_observation_config(self, env: GymEnv) -> None:
        """Record the env's observation settings, or refuse an env whose settings differ from the recorded ones."""
        given = observation_config_of(env)
        check_observation_config(self.observation_config, given, "the env")
        if given is not None:
            self.observation_config = given

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Use another env (as SB3's ``set_env``); a driving env must observe with the model's observation settings.

        :param env: the new env (same spaces and number of slots)
        :param force_reset: reset it before the next ``learn``
        """
        self._take_observation_config(env)
        super().set_env(env, force_reset=force_reset)

    def _check_batch_size(self) -> None:
        """
        Check the rollout size against the minibatch size.

        Done here rather than in ``__init__`` because ``load()`` constructs the model with default arguments and
        restores the saved ones only before calling ``_setup_model``.
        """
        buffer_size = self.n_envs * self.n_steps
        # The advantage std of a single sample is NaN (https://github.com/pytorch/pytorch/issues/29372)
        if self.normalize_advantage and buffer_size < 2:
            raise ValueError(
                f"n_steps * n_envs must be > 1 to normalize advantages, got n_steps={self.n_steps}, n_envs={self.n_envs}"
            )
        if buffer_size % self.batch_size > 0:
            warnings.warn(
                f"batch_size={self.batch_size} does not divide n_steps * n_envs = {buffer_size}: each value-function "
                f"pass ends with a truncated minibatch of {buffer_size % self.batch_size} steps",
                stacklevel=3,
            )

    def collect_rollouts(
        self,
        env: VecEnv,
        callback: BaseCallback,
        rollout_buffer: RolloutBuffer,
        n_rollout_steps: int,
    ) -> bool:
        """
        Run the current policy for ``n_rollout_steps`` steps per env slot and fill the recurrent buffer.

        The buffer stores, with each step, the state the policy received (before the reset that
        ``episode_starts`` triggers inside the policy), so the update can replay each slot's sequence exactly.

        :param env: The training environment
        :param callback: Callback called at each step (and at the beginning and end of the rollout)
        :param rollout_buffer: Buffer to fill (a ``RecurrentRolloutBuffer``)
        :param n_rollout_steps: Number of steps to collect per env slot
        :return: True if the rollout completed, False if the callback stopped it
        """
        assert isinstance(rollout_buffer, RecurrentSequenceRolloutBuffer), "RecurrentTRPO needs its recurrent buffer"
        assert self._last_obs is not None, "No previous observation was provided"
        assert self._last_lstm_states is not None, "_setup_model() was not called"
        self.policy.set_training_mode(False)
        n_steps = 0
        rollout_buffer.reset()
        callback.on_rollout_start()
        lstm_states = self._last_lstm_states

        while n_steps < n_rollout_steps:
            with th.no_grad():
                obs_tensor = as_obs_tensor(self._last_obs, self.device)
                episode_starts = th.as_tensor(self._last_episode_starts, dtype=th.float32, device=self.device)
                actions, values, log_probs, lstm_states = self.policy(obs_tensor, self._last_lstm_states, episode_starts)
            actions_np = actions.cpu().numpy()
            clipped_actions = self._env_actions(actions_np)

            new_obs, rewards, dones, infos = env.step(clipped_actions)
            self.num_timesteps += env.num_envs

            callback.update_locals(locals())
            if not callback.on_step():
                return False
            self._update_info_buffer(infos, dones)
            n_steps += 1

            if isinstance(self.action_space, spaces.Discrete):
                actions_np = actions_np.reshape(-1, 1)
            rewards = self._bootstrap_truncated(rewards, dones, infos, lstm_states)

            rollout_buffer.add(
                self._last_obs,  # type: ignore[arg-type]
                actions_np,
                rewards,
                self._last_episode_starts,  # type: ignore[arg-type]
                values,
                log_probs,
                lstm_states=self._last_lstm_states,
            )
            self._last_obs = new_obs  # type: ignore[assignment]
            self._last_episode_starts = dones
            self._last_lstm_states = lstm_states

        with th.no_grad():
            # Value of the observation after the last step, from the state reached at the end of the rollout
            episode_starts = th.as_tensor(self._last_episode_starts, dtype=th.float32, device=self.device)
            values = self.policy.predict_values(
                as_obs_tensor(self._last_obs, self.device), state_pair(lstm_states.vf), episode_starts
            )
        rollout_buffer.compute_returns_and_advantage(last_values=values, dones=self._last_episode_starts)  # type: ignore[arg-type]

        callback.update_locals(locals())
        callback.on_rollout_end()
        return True

    def _env_actions(self, actions: np.ndarray) -> np.ndarray:
        """
        The actions the env receives for the policy's samples; the rollout buffer always keeps the samples.

        Box actions are squashed by ``tanh`` when the policy has ``squash_actions=True`` (a bounded distribution:
        the mean can never sit in a region where every sample maps to the same action), otherwise clipped to the
        action space, as SB3 does.

        :param actions: (n_envs, act_dim) samples of the policy's distribution
        :return: (n_envs, act_dim) actions to step the env with
        """
        if not isinstance(self.action_space, spaces.Box):
            return actions
        if getattr(self.policy, "squash_actions", False):
            return np.tanh(actions)
        return np.clip(actions, self.action_space.low, self.action_space.high)

    def _bootstrap_truncated(
        self, rewards: np.ndarray, dones: np.ndarray, infos: list[dict[str, Any]], lstm_states: RNNStates
    ) -> np.ndarray:
        """
        Add ``gamma * V(terminal_observation)`` to the reward of slots whose episode was truncated (time limit).

        See https://github.com/DLR-RM/stable-baselines3/issues/633. The values of all such slots come from one batched
        call; the critic state is the one reached after this step, as the terminal observation continues the same
        episode.

        :param rewards: (n_envs,)
        :param dones: (n_envs,)
        :param infos: one info dict per env slot
        :param lstm_states: states after this step, each (n_layers, n_envs, hidden_size)
        :return: (n_envs,) rewards with the bootstrap added
        """
        done_slots = np.flatnonzero(dones)
        if done_slots.size == 0:
            return rewards
        slots = [
            slot
            for slot in done_slots
            if infos[slot].get("TimeLimit.truncated", False) and infos[slot].get("terminal_observation") is not None
        ]
        if not slots:
            return rewards
        index = th.as_tensor(slots, device=self.device)
        terminal_obs = np.stack([infos[slot]["terminal_observation"] for slot in slots])
        # (n_layers, n_envs, hidden) -> (n_layers, n_truncated, hidden)
        states_vf = (lstm_states.vf[0][:, index].contiguous(), lstm_states.vf[1][:, index].contiguous())
        with th.no_grad():
            terminal_values = self.policy.predict_values(
                as_obs_tensor(terminal_obs, self.device), states_vf, th.zeros(len(slots), device=self.device)
            )
        rewards = rewards.copy()
        rewards[slots] += self.gamma * terminal_values.flatten().cpu().numpy()
        return rewards

    def train(self) -> None:
        """
        Make one trust-region step on the whole rollout, then fit the value function.

        Its random draws (the conjugate-gradient start, the value-fit minibatches, any dropout) come from the model's
        own generator, seeded from ``seed``, not from the state the global generators happen to be in.
        """
        with seeded_from(self._train_generator, self.device):
            self._train()

    def _train(self) -> None:
        """The body of :meth:`train`."""
        # Switch to train mode (this affects batch norm / dropout)
        self.policy.set_training_mode(True)
        self._update_learning_rate(self.policy.optimizer)

        # One sample: every env slot's whole sequence, unpadded (mask all ones, kept for masked means anyway)
        rollout_data = next(self.rollout_buffer.get(batch_size=None))
        mask = rollout_data.mask > 1e-8

        # cuDNN's RNN kernels are not twice differentiable; Fisher-vector products differentiate through the GRU twice.
        with th.backends.cudnn.flags(enabled=False):
            result = self._trust_region_step(rollout_data, mask)

        value_losses = self._fit_value_function(rollout_data, mask)
        self._n_updates += 1
        explained_var = explained_variance(self.rollout_buffer.values.flatten(), self.rollout_buffer.returns.flatten())

        self.logger.record("train/policy_objective", result.policy_objective)
        self.logger.record("train/kl_divergence_loss", result.kl_divergence)
        self.logger.record("train/is_line_search_success", float(result.is_success))
        self.logger.record("train/surrogate_gain", result.surrogate_gain)
        self.logger.record("train/line_search_steps", result.n_steps_tried)
        self.logger.record("train/value_loss", float(np.mean(value_losses)) if value_losses else float("nan"))
        self.logger.record("train/explained_variance", explained_var)
        if hasattr(self.policy, "log_std"):
            self.logger.record("train/std", th.exp(self.policy.log_std).mean().item())
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")

    def _action_distribution(self, rollout_data: RecurrentRolloutBufferSamples) -> Distribution:
        """Action distribution of the current policy on the sequences, from the stored initial states."""
        distribution, _ = self.policy.get_distribution(
            rollout_data.observations, state_pair(rollout_data.lstm_states.pi), rollout_data.episode_starts
        )
        return distribution

    @staticmethod
    def _mean_kl(old_distribution: Distribution, distribution: Distribution, mask: th.Tensor) -> th.Tensor:
        """
        Masked mean of KL(old || new) per step, summed over independent action dimensions.

        :return: scalar
        """
        kl = kl_divergence(old_distribution, distribution)
        if kl.ndim > 1:
            # (batch, action_dim) -> (batch,): KL of the joint diagonal Gaussian
            kl = kl.sum(dim=-1)
        return masked_mean(kl, mask)

    @staticmethod
    def _surrogate(
        distribution: Distribution, actions: th.Tensor, advantages: th.Tensor, old_log_prob: th.Tensor, mask: th.Tensor
    ) -> th.Tensor:
        """Masked mean of ``ratio * advantage``, the importance-sampled surrogate objective (scalar)."""
        ratio = th.exp(distribution.log_prob(actions) - old_log_prob)
        return masked_mean(ratio * advantages, mask)

    def fisher_vector_product(
        self, params: list[nn.Parameter], kl_gradient: th.Tensor, vector: th.Tensor, retain_graph: bool = True
    ) -> th.Tensor:
        """
        Damped Fisher-vector product :math:`(F + \\lambda I) v`, as the Hessian-vector product of the mean KL.

        :param params: actor parameters, in the order of ``kl_gradient``
        :param kl_gradient: (n_actor_params,) gradient of the mean KL built with ``create_graph=True``
        :param vector: (n_actor_params,)
        :param retain_graph: keep the graph for further products
        :return: (n_actor_params,)
        """
        return flat_grad(th.dot(kl_gradient, vector), params, retain_graph=retain_graph) + self.cg_damping * vector

    def _trust_region_step(self, rollout_data: RecurrentRolloutBufferSamples, mask: th.Tensor) -> LineSearchResult:
        """
        Natural-gradient step with backtracking line search on the actor parameters.

        :param rollout_data: the whole rollout, one sequence per env slot
        :param mask: (batch,) boolean, True for real steps
        :return: what happened, for logging
        """
        actor_params = actor_parameters(self.policy)
        actions = rollout_data.actions
        if isinstance(self.action_space, spaces.Discrete):
            actions = actions.long().flatten()
        advantages = rollout_data.advantages
        if self.normalize_advantage:
            advantages = (advantages - advantages[mask].mean()) / (advantages[mask].std() + 1e-8)

        with th.no_grad():
            # A shallow copy keeps the old torch distribution: SB3 reuses the Distribution object on the next call.
            old_distribution = copy.copy(self._action_distribution(rollout_data))
        distribution = self._action_distribution(rollout_data)
        objective = self._surrogate(distribution, actions, advantages, rollout_data.old_log_prob, mask)
        if self.fisher_sub_sampling_factor > 1:
            # The Fisher matrix is estimated on every k-th sequence only (whole sequences, so the recurrence is kept)
            fisher_data = every_kth_sequence(rollout_data, self.fisher_sub_sampling_factor)
            fisher_mask = fisher_data.mask > 1e-8
            with th.no_grad():
                fisher_old = copy.copy(self._action_distribution(fisher_data))
            kl = self._mean_kl(fisher_old, self._action_distribution(fisher_data), fisher_mask)
        else:
            kl = self._mean_kl(old_distribution, distribution, mask)

        policy_gradient = flat_grad(objective, actor_params, retain_graph=True)
        kl_gradient = flat_grad(kl, actor_params, create_graph=True, retain_graph=True)
        n_actor_params = sum(param.numel() for param in actor_params)
        if policy_gradient.numel() != n_actor_params or kl_gradient.numel() != n_actor_params:
            raise RuntimeError(
                f"Some actor parameters do not affect the action distribution ({n_actor_params} parameters, "
                f"{policy_gradient.numel()} surrogate and {kl_gradient.numel()} KL gradient entries)"
            )

        fisher_product = partial(self.fisher_vector_product, actor_params, kl_gradient)
        direction = conjugate_gradient_solver(fisher_product, policy_gradient, max_iter=self.cg_max_steps)
        curvature = th.dot(direction, fisher_product(direction, retain_graph=False)).item()
        objective_before = objective.item()
        if not np.isfinite(curvature) or curvature <= 0:
            return LineSearchResult(objective_before, 0.0, False, 0.0, 0)
        # Largest step whose quadratic KL model equals target_kl
        full_step = np.sqrt(2.0 * self.target_kl / curvature) * direction

        original = th.cat([param.detach().reshape(-1) for param in actor_params]).clone()
        step_coefficient = 1.0
        with th.no_grad():
            for n_tried in range(1, self.line_search_max_iter + 1):
                assign_flat_(actor_params, original + step_coefficient * full_step)
                candidate = self._action_distribution(rollout_data)
                new_objective = self._surrogate(candidate, actions, advantages, rollout_data.old_log_prob, mask).item()
                new_kl = self._mean_kl(old_distribution, candidate, mask).item()
                # Accept only a step that improves the surrogate and stays inside the trust region
                if new_kl < self.target_kl and new_objective > objective_before:
                    return LineSearchResult(new_objective, new_kl, True, new_objective - objective_before, n_tried)
                step_coefficient *= self.line_search_shrinking_factor
        # No step size passed: back to the old policy
        assign_flat_(actor_params, original)
        return LineSearchResult(objective_before, 0.0, False, 0.0, self.line_search_max_iter)

    def _critic_is_recurrent(self) -> bool:
        """Whether the value function reads an RNN state (own RNN, or contrib's shared LSTM)."""
        return self.policy.lstm_critic is not None or self.policy.shared_lstm

    def _fit_value_function(self, rollout_data: RecurrentRolloutBufferSamples, mask: th.Tensor) -> list[float]:
        """
        ``n_critic_updates`` passes of minibatch Adam on the squared error to the GAE returns.

        A feedforward critic samples individual steps (no sequences needed); a recurrent one uses contrib's
        padded sequence minibatches. Only critic parameters receive gradients.

        :param rollout_data: the whole rollout, one sequence per env slot
        :param mask: (batch,) boolean, True for real steps
        :return: the loss of every minibatch
        """
        critic_params = critic_parameters(self.policy)
        value_losses: list[float] = []
        if self._critic_is_recurrent():
            for _ in range(self.n_critic_updates):
                for batch in self.rollout_buffer.get(self.batch_size):
                    batch_mask = batch.mask > 1e-8
                    values = self.policy.predict_values(
                        batch.observations, state_pair(batch.lstm_states.vf), batch.episode_starts
                    )
                    value_loss = masked_mean((batch.returns - values.flatten()) ** 2, batch_mask)
                    self._critic_step(value_loss, critic_params)
                    value_losses.append(value_loss.item())
            return value_losses

        observations = rollout_data.observations[mask]
        returns = rollout_data.returns[mask]
        # A feedforward critic ignores these state and episode-start arguments of predict_values
        unused_states = state_pair(rollout_data.lstm_states.vf)
        unused_starts = th.zeros(1, device=self.device)
        for _ in range(self.n_critic_updates):
            for indices in th.randperm(returns.shape[0], device=self.device).split(self.batch_size):  # seeded: see train()
                values = self.policy.predict_values(observations[indices], unused_states, unused_starts)
                value_loss = th.mean((returns[indices] - values.flatten()) ** 2)
                self._critic_step(value_loss, critic_params)
                value_losses.append(value_loss.item())
        return value_losses

    def _critic_step(self, value_loss: th.Tensor, critic_params: list[nn.Parameter]) -> None:
        """One optimizer step on the critic parameters only (actor parameters get no gradient)."""
        self.policy.optimizer.zero_grad()
        value_loss.backward(inputs=critic_params)
        self.policy.optimizer.step()

    def learn(
        self: SelfRecurrentTRPO,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 1,
        tb_log_name: str | None = None,
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfRecurrentTRPO:
        """SB3's ``learn``; ``tb_log_name`` defaults to the class name (``"PSGAIL"`` for a PSGAIL model).

        :param tb_log_name: the name of the run for TensorBoard logging (None: the algorithm's class name)
        """
        return super().learn(
            total_timesteps=total_timesteps,
            callback=callback,
            log_interval=log_interval,
            tb_log_name=type(self).__name__ if tb_log_name is None else tb_log_name,
            reset_num_timesteps=reset_num_timesteps,
            progress_bar=progress_bar,
        )

    def _excluded_save_params(self) -> list[str]:
        # The carried hidden states are tensors tied to the current env; _setup_model re-creates them on load.
        # The generator restarts from the seed on load; a checkpoint's training state carries its position.
        return [*super()._excluded_save_params(), "_last_lstm_states", "_train_generator"]

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save the model to a zip (as SB3 does), recording its class, by which :meth:`load` checks it.

        :param path: where to save (".zip" is added when missing), or a binary file object
        :param exclude: names of parameters that should be excluded in addition to the default ones
        :param include: names of parameters that might be excluded but should be included anyway
        """
        self._saved_class = type(self).__name__
        super().save(path, exclude=exclude, include=include)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfRecurrentTRPO],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        **kwargs: Any,
    ) -> SelfRecurrentTRPO:
        """Load a model saved by :meth:`save` (SB3's ``load``, with the file checked first).

        :param path: the saved zip, or a binary file object
        :param env: the environment to run the loaded model on (None: prediction only)
        :param device: torch device
        :param custom_objects: objects to use instead of the saved ones
        :param print_system_info: print the saved and the current system info
        :param force_reset: reset the env before training
        :param kwargs: attributes to change on the loaded model
        :raises FileNotFoundError: there is no such file
        :raises ValueError: the file is not a readable model zip, or holds a model of another class
        """
        data, names = read_model_data(path)
        saved = saved_class_name(data, names)
        if cls.__name__ == "RecurrentTRPO" and saved not in ("RecurrentTRPO", "?"):
            where = os.fspath(path) if isinstance(path, str | os.PathLike) else getattr(path, "name", "the file object")
            raise ValueError(f"{where}: is a {saved} model, not a RecurrentTRPO one: load it with {saved}.load")
        return super().load(
            os.fspath(path) if isinstance(path, str | os.PathLike) else path,
            env=env,
            device=device,
            custom_objects=custom_objects,
            print_system_info=print_system_info,
            force_reset=force_reset,
            **kwargs,
        )
