"""VecEnv wrapper that replaces the environment's reward by the discriminator's, and the callback that logs it.

The discriminator scores the pair :math:`(o_t, a_t)`: the observation the policy acted on and the action it took there,
the same pairing as the expert data (expert actions are the logged accelerations and turn rates *at* ``t``). The
score becomes the reward of the step :math:`t \\to t+1`:

.. math::

    r_t = \\operatorname{clip}\\left(\\frac{D(o_t, a_t) - \\mu}{\\sqrt{\\sigma^2 + \\epsilon}}, -c, c\\right)
        + w \\, r^{\\mathrm{env}}_t,

with :math:`D` high on expert pairs (so imitating the expert is rewarded), :math:`\\mu, \\sigma^2` running statistics
of the score over every step and slot (SB3's ``RunningMeanStd``), :math:`c = 10` and :math:`w` the
``env_reward_weight`` (0 by default: pure imitation; > 0 adds the env's own reward, which is how reward augmentation
plugs in). The normalisation makes the reward zero-mean and unit-variance before TRPO, as the PS-GAIL paper
states (the original code clips the score at ±100 and divides by a running std).

Which pair is scored, exactly. ``step_async`` receives :math:`a_t`; the wrapper keeps the observation the
previous ``reset()``/``step_wait()`` returned, which is :math:`o_t`. For a slot that is done at step ``t`` the inner
VecEnv returns the *first observation of the next episode* (it auto-resets) and puts :math:`o_{t+1}` in
``info["terminal_observation"]``; the pair scored for that final step is still :math:`(o_t, a_t)` of the ending
episode (the pre-reset observation), and the reset observation becomes :math:`o_0` of the next episode. Neither
:math:`o_{t+1}` nor the terminal observation is ever scored.

Action clipping. SB3 clips Box actions to the action space before ``env.step``, and our environment clips again
before rescaling to physical units; expert actions lie in [-1, 1]. The wrapper therefore scores the action clipped
to the action-space bounds, the one the env applies, while passing the actions on unchanged. The discriminator must be
trained on clipped policy actions too (``DiscriminatorTrainer(action_space=...)``; SB3's rollout buffer keeps the unclipped
Gaussian sample), or on the pairs this wrapper records (``record_samples=True``).

Windows. With ``sequence_length`` L > 1 the discriminator scores the window of the last L pairs of the slot's
episode ending at :math:`(o_t, a_t)`, not the pair alone. The wrapper keeps, per slot, that window of the last L
pairs (scored actions, raw observations); a slot's first pair of an episode (after ``reset()`` or a done) fills its
whole window, and each later pair shifts in from the right, so a vehicle that entered :math:`k < L - 1` steps ago has
its first pair repeated at the front: the padding rule of :mod:`sb3_psgail.adversarial.sequences`, which the expert
windows and the discriminator's training windows follow too.

Wrap the raw environment: the discriminator compares against raw expert features. An observation-normalising
``VecNormalize`` goes *above* this wrapper, with ``norm_reward=False``.
"""

from __future__ import annotations

import copy
from collections import deque
from collections.abc import Callable
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.running_mean_std import RunningMeanStd
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvObs, VecEnvStepReturn

from sb3_psgail.adversarial.discriminator import WGANGPDiscriminator
from sb3_psgail.adversarial.sequences import check_sequence_length

#: ``reward_fn(obs, acts) -> scores``: obs (num_envs, obs_dim), acts (num_envs, act_dim) -> (num_envs,), expert is high;
#: with ``sequence_length`` L > 1, windows obs (num_envs, L, obs_dim), acts (num_envs, L, act_dim).
RewardFn = Callable[[np.ndarray, np.ndarray], np.ndarray]


class VecDiscriminatorReward(VecEnvWrapper):
    """Replace the reward of a VecEnv by the normalised discriminator score of (observation, action).

    ``info["original_env_rew"]`` keeps the env's reward, ``info["discriminator_score"]`` the raw score and
    ``info["discriminator_reward"]`` the normalised, clipped discriminator term of the emitted reward. See the module
    docstring for
    the formula and for which (observation, action) pair is scored.

    :param venv: the VecEnv to wrap (raw observations, flat ``Box`` observation and action spaces)
    :param reward_fn: a :class:`~sb3_psgail.adversarial.discriminator.WGANGPDiscriminator` (scored in eval mode, without
        gradients,
        in one batch over all slots) or any ``reward_fn(obs, acts) -> scores`` callable
    :param normalize_reward: z-score the discriminator score with running statistics (otherwise the raw score is used and
        not clipped)
    :param update_stats: update the running statistics on every step (turn off for evaluation, like
        ``VecNormalize.training``)
    :param clip_reward: clip the normalised score to ``±clip_reward``
    :param env_reward_weight: weight ``w`` of the env's own reward added to the discriminator term
    :param clip_actions: score actions clipped to the action-space bounds (what the env applies)
    :param epsilon: added to the variance before the square root
    :param center_reward: subtract the running mean of the score (True: z-score; False: divide by the running
        standard deviation only, as the original code did)
    :param score_clip: clip the raw score to ``±score_clip`` before normalising (the original: 100; None: no clip)
    :param stats_momentum: None (default) keeps cumulative statistics over every step (SB3's ``RunningMeanStd``);
        a value α in (0, 1] keeps exponential moving averages instead, updated once per step batch with weight α
        (the original: α = 0.01)
    :param stats_window_size: episodes kept for ``rollout/ep_rew_wrapped_mean`` (as SB3's ``ep_info_buffer``)
    :param record_samples: keep every scored (observation, action) pair (with L > 1: every scored window) for
        :meth:`pop_samples`, so the discriminator can be trained on exactly what it scored
    :param sequence_length: L, pairs per scored window (1: the pair alone); see the module docstring. A discriminator
        given as ``reward_fn`` must score windows of this length. The adversarial trainers set it from their
        ``discriminator_sequence_length``
    """

    def __init__(
        self,
        venv: VecEnv,
        reward_fn: WGANGPDiscriminator | RewardFn,
        *,
        normalize_reward: bool = True,
        update_stats: bool = True,
        clip_reward: float = 10.0,
        env_reward_weight: float = 0.0,
        clip_actions: bool = True,
        epsilon: float = 1e-8,
        center_reward: bool = True,
        score_clip: float | None = None,
        stats_momentum: float | None = None,
        stats_window_size: int = 100,
        record_samples: bool = False,
        sequence_length: int = 1,
    ) -> None:
        super().__init__(venv)
        sequence_length = check_sequence_length(sequence_length, "sequence_length")
        obs_space, act_space = self.observation_space, self.action_space
        if not isinstance(obs_space, spaces.Box) or len(obs_space.shape) != 1:
            raise ValueError(f"VecDiscriminatorReward needs a flat Box observation space, got {obs_space}")
        if not isinstance(act_space, spaces.Box) or len(act_space.shape) != 1:
            raise ValueError(f"VecDiscriminatorReward needs a flat Box action space, got {act_space}")
        if clip_reward <= 0:
            raise ValueError(f"clip_reward must be > 0, got {clip_reward}")
        if score_clip is not None and not score_clip > 0:
            raise ValueError(f"score_clip must be > 0 or None, got {score_clip}")
        if stats_momentum is not None and not 0 < stats_momentum <= 1:
            raise ValueError(f"stats_momentum must be in (0, 1] or None, got {stats_momentum}")
        if isinstance(reward_fn, WGANGPDiscriminator):
            if (reward_fn.observation_dim, reward_fn.action_dim) != (obs_space.shape[0], act_space.shape[0]):
                raise ValueError(
                    f"discriminator takes obs_dim={reward_fn.observation_dim}, act_dim={reward_fn.action_dim}, but the env "
                    f"has "
                    f"observations {obs_space.shape} and actions {act_space.shape}"
                )
            if reward_fn.sequence_length != sequence_length:
                raise ValueError(
                    f"the discriminator scores windows of sequence_length={reward_fn.sequence_length} pairs, the wrapper "
                    f"was given sequence_length={sequence_length}"
                )
            self.reward_fn: RewardFn = reward_fn.predict_scores
        else:
            self.reward_fn = reward_fn
        self.normalize_reward = normalize_reward
        self.update_stats = update_stats
        self.clip_reward = clip_reward
        self.env_reward_weight = env_reward_weight
        self.clip_actions = clip_actions
        self.epsilon = epsilon
        self.center_reward = center_reward
        self.score_clip = score_clip
        self.stats_momentum = stats_momentum
        self.record_samples = record_samples
        self.stats_window_size = stats_window_size
        self.score_rms = RunningMeanStd(shape=())
        self.episode_rewards: deque[float] = deque(maxlen=stats_window_size)
        self._episode_returns = np.zeros(self.num_envs, dtype=np.float64)
        self._last_obs: np.ndarray | None = None
        self._last_actions: np.ndarray | None = None
        self._samples: list[tuple[np.ndarray, np.ndarray]] = []
        self.sequence_length = sequence_length
        # (num_envs, L, dim) each slot's window of its last L pairs, oldest first (L > 1 only), and the slots whose
        # next pair starts an episode
        self._window_obs: np.ndarray | None = None
        self._window_acts: np.ndarray | None = None
        self._window_starts = np.ones(self.num_envs, dtype=bool)
        if sequence_length > 1:
            self._window_obs = np.zeros((self.num_envs, sequence_length, obs_space.shape[0]), dtype=np.float32)
            self._window_acts = np.zeros((self.num_envs, sequence_length, act_space.shape[0]), dtype=np.float32)
        self.reset_reward_stats()

    # --- VecEnv interface -------------------------------------------------------------------------------------------

    def reset(self) -> VecEnvObs:
        """Reset the wrapped env; every slot starts a new episode.

        :return: (num_envs, obs_dim) first observations
        """
        obs = self.venv.reset()
        self._last_obs = np.array(obs, copy=True)
        self._last_actions = None
        self._episode_returns[:] = 0.0
        self._window_starts[:] = True
        return obs

    def step_async(self, actions: np.ndarray) -> None:
        """Remember :math:`a_t` (clipped to the bounds, for scoring) and pass the actions on unchanged.

        :param actions: (num_envs, act_dim) actions
        """
        actions = np.asarray(actions)
        expected = (self.num_envs, *self.action_space.shape)  # type: ignore[misc]
        if actions.shape != expected:
            raise ValueError(f"expected actions of shape {expected}, got {actions.shape}")
        scored = np.array(actions, dtype=np.float32, copy=True)
        if self.clip_actions:
            assert isinstance(self.action_space, spaces.Box)
            np.clip(scored, self.action_space.low, self.action_space.high, out=scored)
        self._last_actions = scored
        self.venv.step_async(actions)

    def step_wait(self) -> VecEnvStepReturn:
        """Step the wrapped env and replace its reward by the discriminator's (see the module docstring).

        :return: observations (num_envs, obs_dim), rewards (num_envs,) float32, dones (num_envs,), infos
        """
        if self._last_obs is None or self._last_actions is None:
            raise RuntimeError("VecDiscriminatorReward: call reset() and step_async() before step_wait()")
        obs, env_rewards, dones, infos = self.venv.step_wait()
        if self.sequence_length == 1:
            scores = self._score(self._last_obs, self._last_actions)
            if self.record_samples:
                self._samples.append((self._last_obs, self._last_actions))
        else:
            scores = self._score_window(self._last_obs, self._last_actions)
            self._window_starts = np.array(dones, dtype=bool, copy=True)
            if self.record_samples:
                assert self._window_obs is not None and self._window_acts is not None
                self._samples.append((self._window_obs.copy(), self._window_acts.copy()))
        discriminator_rewards = self.normalize_score(scores, update=self.update_stats)
        rewards = (discriminator_rewards + self.env_reward_weight * env_rewards).astype(np.float32)
        for i, info in enumerate(infos):
            info["original_env_rew"] = env_rewards[i]
            info["discriminator_score"] = float(scores[i])
            info["discriminator_reward"] = float(discriminator_rewards[i])

        # Episode returns of the emitted reward, for rollout/ep_rew_wrapped_mean.
        self._episode_returns += rewards
        done_slots = np.flatnonzero(dones)
        self.episode_rewards.extend(self._episode_returns[done_slots].tolist())
        self._episode_returns[done_slots] = 0.0
        self._reward_sum += float(rewards.sum())
        self._reward_sq_sum += float(np.square(rewards, dtype=np.float64).sum())
        self._reward_count += len(rewards)

        self._last_obs = np.array(obs, copy=True)
        self._last_actions = None
        return obs, rewards, dones, infos

    # --- scoring and normalisation ----------------------------------------------------------------------------------

    @staticmethod
    def _check_finite(obs: np.ndarray, actions: np.ndarray) -> None:
        for name, array in (("observation", obs), ("action", actions)):
            finite = np.isfinite(array)
            if not finite.all():
                slots = np.flatnonzero(~finite.all(axis=1))
                raise ValueError(
                    f"VecDiscriminatorReward: non-finite {name} (NaN or inf) in env slots {slots[:10].tolist()}; "
                    "the discriminator cannot score it"
                )

    def _score(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Discriminator scores of (obs, actions), checked for NaN on the way in and out.

        :param obs: (num_envs, obs_dim) observations
        :param actions: (num_envs, act_dim) actions
        :return: (num_envs,) float64 scores
        """
        self._check_finite(obs, actions)
        return self._checked_scores(self.reward_fn(obs, actions))

    def _score_window(self, obs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        """Shift the pair (obs, actions) into each slot's window (filling it at an episode's first pair) and score the
        windows.

        :param obs: (num_envs, obs_dim) observations
        :param actions: (num_envs, act_dim) actions
        :return: (num_envs,) float64 scores
        """
        self._check_finite(obs, actions)
        w_obs, w_acts, starts = self._window_obs, self._window_acts, self._window_starts
        assert w_obs is not None and w_acts is not None
        # numpy copies overlapping slices correctly: each window loses its oldest pair
        w_obs[:, :-1] = w_obs[:, 1:]
        w_acts[:, :-1] = w_acts[:, 1:]
        w_obs[:, -1] = obs
        w_acts[:, -1] = actions
        # a slot's first pair of an episode is its whole window: the padding rule (repeat the first pair)
        w_obs[starts] = obs[starts][:, None, :]
        w_acts[starts] = actions[starts][:, None, :]
        return self._checked_scores(self.reward_fn(w_obs, w_acts))

    def window_history(self) -> tuple[np.ndarray, np.ndarray]:
        """Each slot's last L - 1 pairs (of the window that ends at its latest pair), time-major: what a window of the
        next step reaches back to (see :func:`~sb3_psgail.adversarial.sequences.rollout_windows`). Meaningless for a
        slot whose next pair starts an episode; zeros before the first step.

        :return: observations (L - 1, num_envs, obs_dim) and actions (L - 1, num_envs, act_dim), copies
        """
        if self._window_obs is None or self._window_acts is None:
            raise ValueError("window_history() needs sequence_length > 1")
        # (num_envs, L - 1, d) -> (L - 1, num_envs, d)
        return self._window_obs[:, 1:].transpose(1, 0, 2).copy(), self._window_acts[:, 1:].transpose(1, 0, 2).copy()

    def _checked_scores(self, raw: np.ndarray) -> np.ndarray:
        scores = np.asarray(raw, dtype=np.float64)
        if scores.shape != (self.num_envs,):
            raise ValueError(f"reward_fn must return shape ({self.num_envs},), got {scores.shape}")
        if not np.isfinite(scores).all():
            raise ValueError(f"reward_fn returned non-finite scores in env slots {np.flatnonzero(~np.isfinite(scores))}")
        return scores

    def normalize_score(self, scores: np.ndarray, update: bool = False) -> np.ndarray:
        """Turn raw discriminator scores into the discriminator term of the reward.

        :param scores: (n,) raw scores
        :param update: first update the running statistics with ``scores``
        :return: (n,) float64 normalised and clipped scores (the raw scores if ``normalize_reward`` is off)
        """
        if self.score_clip is not None:
            scores = np.clip(scores, -self.score_clip, self.score_clip)
        if not self.normalize_reward:
            return scores
        if update:
            self._update_stats(scores)
        center = self.score_rms.mean if self.center_reward else 0.0
        normalized = (scores - center) / np.sqrt(self.score_rms.var + self.epsilon)
        return np.clip(normalized, -self.clip_reward, self.clip_reward)

    def _update_stats(self, scores: np.ndarray) -> None:
        """Update the score statistics: cumulative, or exponential moving averages with ``stats_momentum``."""
        if self.stats_momentum is None or self.score_rms.count < 1:
            # the first batch initialises the averages too (an average of nothing has no meaning)
            self.score_rms.update(scores)
            return
        alpha = self.stats_momentum
        mean = (1 - alpha) * self.score_rms.mean + alpha * float(np.mean(scores))
        # the original keeps a moving average of the squared score around the moving mean
        var = (1 - alpha) * self.score_rms.var + alpha * float(np.mean(np.square(scores - mean)))
        self.score_rms.mean = np.asarray(mean, dtype=np.float64)
        self.score_rms.var = np.asarray(var, dtype=np.float64)
        self.score_rms.count += len(scores)

    def get_state(self) -> dict[str, float]:
        """State of the score normaliser, to save next to the model.

        :return: ``{"mean", "var", "count"}``
        """
        return {"mean": float(self.score_rms.mean), "var": float(self.score_rms.var), "count": float(self.score_rms.count)}

    def set_state(self, state: dict[str, float]) -> None:
        """Restore the score normaliser from :meth:`get_state`.

        :param state: ``{"mean", "var", "count"}``
        """
        missing = {"mean", "var", "count"} - set(state)
        if missing:
            raise ValueError(f"normaliser state lacks keys {sorted(missing)}, got {sorted(state)}")
        if not (state["var"] >= 0 and state["count"] > 0 and np.isfinite([state["mean"], state["var"]]).all()):
            raise ValueError(f"invalid normaliser state {state}: need finite mean, var >= 0 and count > 0")
        self.score_rms.mean = np.asarray(state["mean"], dtype=np.float64)
        self.score_rms.var = np.asarray(state["var"], dtype=np.float64)
        self.score_rms.count = float(state["count"])

    def training_state(self) -> dict[str, Any]:
        """Everything the next steps depend on (normaliser, the pending observation, episode returns), for an exact
        resume of training; :meth:`get_state` is the part saved inside the model zip.

        :return: picklable state for :meth:`set_training_state`
        """
        return copy.deepcopy(
            {
                "score_rms": self.score_rms,
                "last_obs": self._last_obs,
                "episode_returns": self._episode_returns,
                "episode_rewards": list(self.episode_rewards),
                "window_obs": self._window_obs,
                "window_acts": self._window_acts,
                "window_starts": self._window_starts,
            }
        )

    def set_training_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`training_state` returned.

        :param state: state dictionary
        """
        state = copy.deepcopy(state)
        if state["episode_returns"].shape != self._episode_returns.shape:
            raise ValueError(
                f"reward wrapper state of {len(state['episode_returns'])} slots cannot be restored into {self.num_envs} slots"
            )
        self.score_rms = state["score_rms"]
        self._last_obs = state["last_obs"]
        self._last_actions = None
        self._episode_returns = state["episode_returns"]
        self.episode_rewards.clear()
        self.episode_rewards.extend(state["episode_rewards"])
        if self.sequence_length > 1:
            window_obs = state.get("window_obs")
            if window_obs is None or window_obs.shape != self._window_obs.shape:  # type: ignore[union-attr]
                raise ValueError(
                    f"the reward wrapper state holds no windows of sequence_length={self.sequence_length} "
                    f"(got {None if window_obs is None else window_obs.shape}); it was taken with another sequence_length"
                )
            self._window_obs, self._window_acts = window_obs, state["window_acts"]
            self._window_starts = state["window_starts"]

    # --- statistics and samples -------------------------------------------------------------------------------------

    def reward_stats(self) -> dict[str, float]:
        """Mean and std of the rewards emitted since the last :meth:`reset_reward_stats`.

        :return: ``{"disc/reward_mean", "disc/reward_std", "n"}`` (NaN mean and std when no step was taken)
        """
        n = self._reward_count
        if n == 0:
            return {"disc/reward_mean": float("nan"), "disc/reward_std": float("nan"), "n": 0.0}
        mean = self._reward_sum / n
        var = max(self._reward_sq_sum / n - mean**2, 0.0)
        return {"disc/reward_mean": mean, "disc/reward_std": float(np.sqrt(var)), "n": float(n)}

    def reset_reward_stats(self) -> None:
        """Start a new window for :meth:`reward_stats`."""
        self._reward_sum = 0.0
        self._reward_sq_sum = 0.0
        self._reward_count = 0

    def pop_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """The (observation, action) pairs scored since the last call (``record_samples=True`` only), then forget them.

        :return: obs (num_steps * num_envs, obs_dim) and the clipped acts (num_steps * num_envs, act_dim), step-major;
            with ``sequence_length`` L > 1 the scored windows, (num_steps * num_envs, L, obs_dim) and (..., L, act_dim)
        """
        if not self.record_samples:
            raise RuntimeError("pop_samples() needs VecDiscriminatorReward(record_samples=True)")
        if not self._samples:
            raise ValueError("no samples were recorded since the last pop_samples()")
        obs = np.concatenate([o for o, _ in self._samples], axis=0)
        acts = np.concatenate([a for _, a in self._samples], axis=0)
        self._samples = []
        return obs, acts


class WrappedRewardCallback(BaseCallback):
    """Log the reward :class:`VecDiscriminatorReward` emitted during each rollout.

    Records at the end of every rollout ``disc/reward_mean`` and ``disc/reward_std`` (over the steps of that
    rollout) and ``rollout/ep_rew_wrapped_mean`` (mean return of the emitted reward over the last
    ``stats_window_size`` finished episodes, the same window as SB3's ``rollout/ep_rew_mean``).

    :param venv: the reward wrapper (passed explicitly: the model's env may wrap it further)
    :param verbose: verbosity
    """

    def __init__(self, venv: VecDiscriminatorReward, verbose: int = 0) -> None:
        super().__init__(verbose)
        self.venv = venv

    def _on_rollout_start(self) -> None:
        self.venv.reset_reward_stats()

    def _on_step(self) -> bool:
        return True

    def _on_rollout_end(self) -> None:
        stats = self.venv.reward_stats()
        if stats["n"] > 0:
            self.logger.record("disc/reward_mean", stats["disc/reward_mean"])
            self.logger.record("disc/reward_std", stats["disc/reward_std"])
        if self.venv.episode_rewards:
            self.logger.record("rollout/ep_rew_wrapped_mean", float(np.mean(self.venv.episode_rewards)))
