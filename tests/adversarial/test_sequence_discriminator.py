"""The discriminator of windows (``discriminator_sequence_length`` > 1): the windows, the padding rule, the online reward
against the buffer's windows, the GRU, the option's errors, and L = 1 being the per-pair discriminator exactly."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch as th
from stable_baselines3.common.logger import configure

from sb3_psgail.adversarial import GAIL, PSGAIL, RAIL, WGANGPDiscriminator
from sb3_psgail.adversarial.checkpoint import load_checkpoint, save_checkpoint
from sb3_psgail.adversarial.discriminator import DiscriminatorTrainer, gradient_penalty
from sb3_psgail.adversarial.discriminator import trainer as discriminator_trainer_module
from sb3_psgail.adversarial.discriminator.network import WindowGRU
from sb3_psgail.adversarial.inputs import demonstration_arrays, demonstration_segment_starts
from sb3_psgail.adversarial.sample_memory import PolicySampleReplay
from sb3_psgail.adversarial.sequences import rollout_windows, track_starts, window_indices
from sb3_psgail.envs import DrivingVecEnv
from sb3_psgail.experts.demonstrations import extract_demonstrations
from sb3_psgail.testing.scenes import make_straight_road_scene

TINY = {
    "n_steps": 8,
    "batch_size": 16,
    "seed": 3,
    "device": "cpu",
    "discriminator_trainer_kwargs": {"n_epochs": 1, "batch_size": 64},
}


@pytest.fixture(scope="module")
def scene():
    return make_straight_road_scene(12, 60, rng=np.random.default_rng(0), num_lanes=3)


@pytest.fixture(scope="module")
def demos(scene):
    return extract_demonstrations([scene])


def make_env(scene, seed=5):
    # horizon 12 with 8 steps per rollout: episodes start mid-rollout and windows reach back into the previous rollout
    return DrivingVecEnv([scene], n_slots=4, agents_per_scene=2, horizon=12, seed=seed)


def assert_windows_follow_segments(windows: np.ndarray, is_start: np.ndarray, length: int) -> None:
    """Every window lies in the segment of its last row, consecutive, padded at the front with the segment's first row."""
    starts = is_start.reshape(-1)  # flat rows, time-major
    columns = 1 if is_start.ndim == 1 else is_start.shape[1]
    segment_of = np.empty(len(starts), dtype=np.int64)
    for column in range(columns):  # the reference, row by row (the library's is vectorised)
        first = 0
        for t in range(len(starts) // columns):
            row = t * columns + column
            if starts[row] or t == 0:
                first = row
            segment_of[row] = first
    flat = windows.reshape(-1, length)
    rows = np.arange(len(flat))
    assert np.array_equal(flat[:, -1], rows)
    for row, window in zip(rows, flat, strict=True):
        first = segment_of[row]
        expected = [max(row - k * columns, first) for k in range(length - 1, -1, -1)]
        assert window.tolist() == expected, (row, window, expected)


# ----------------------------------------------------------------------------------------------------------------------
# windows and the padding rule
@pytest.mark.parametrize("length", [1, 2, 5])
def test_windows_never_cross_a_start_and_repeat_the_first_pair(length: int) -> None:
    rng = np.random.default_rng(0)
    rollout = rng.random((30, 4)) < 0.15  # (num_steps, num_envs)
    windows = window_indices(rollout, length)
    assert windows.shape == (30, 4, length)
    assert_windows_follow_segments(windows, rollout, length)
    tracks = rng.random(40) < 0.1
    assert_windows_follow_segments(window_indices(tracks, length), tracks, length)
    # a segment shorter than the window: its first row fills the front
    short = np.zeros(6, dtype=bool)
    short[[0, 4]] = True
    assert window_indices(short, 3)[5].tolist() == [4, 4, 5]
    assert window_indices(short, 3)[4].tolist() == [4, 4, 4]


def test_rollout_windows_use_the_history_only_within_an_episode() -> None:
    length, num_steps, num_envs, d = 3, 4, 2, 1
    history_obs = np.array([[[-2.0], [-20.0]], [[-1.0], [-10.0]]], dtype=np.float32)  # (L - 1, num_envs, d)
    obs = np.arange(num_steps * num_envs, dtype=np.float32).reshape(num_steps, num_envs, d)
    starts = np.zeros((num_steps, num_envs), dtype=bool)
    starts[0, 1] = True  # slot 1's episode starts with the rollout: its history belongs to the previous episode
    starts[2, 0] = True
    rows_obs, rows_acts, windows = rollout_windows(history_obs, history_obs, obs, obs, starts)
    got = rows_obs[windows][..., 0].reshape(num_steps, num_envs, length)
    assert got[0, 0].tolist() == [-2, -1, 0] and got[1, 0].tolist() == [-1, 0, 2]
    assert got[2, 0].tolist() == [4, 4, 4] and got[3, 0].tolist() == [4, 4, 6]  # a new episode, padded
    assert got[0, 1].tolist() == [1, 1, 1] and got[1, 1].tolist() == [1, 1, 3] and got[3, 1].tolist() == [3, 5, 7]
    assert np.array_equal(rows_obs, rows_acts)


def test_expert_windows_stay_in_one_track_and_its_consecutive_frames(demos) -> None:
    # a gap in one track's frames starts a new segment there, as a new track would
    gapped = list(demos)
    d = gapped[0]
    frames = d.frames.copy()
    frames[5:] += 3
    gapped[0] = dataclasses.replace(d, frames=frames)
    starts = demonstration_segment_starts(gapped)
    lengths = [len(x) for x in gapped]
    assert starts is not None and starts.sum() == len(gapped) + 1 and starts[5]
    windows = window_indices(starts, 4)
    assert_windows_follow_segments(windows, starts, 4)
    track_of = np.repeat(np.arange(len(gapped)), lengths)
    assert (track_of[windows] == track_of[:, None]).all()
    obs, _ = demonstration_arrays(gapped)
    assert np.array_equal(obs[windows[1]], obs[[0, 0, 0, 1]])  # near a track's start: its first pair repeated
    assert demonstration_segment_starts((obs, obs[:, :2])) is None
    assert track_starts(np.array([2, 3])).tolist() == [True, False, True, False, False]


# ----------------------------------------------------------------------------------------------------------------------
# the reward, online and after the fact
def test_online_window_reward_equals_the_buffer_windows(scene, demos) -> None:
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_sequence_length=3, **TINY)
    model.set_logger(configure(None, []))
    scored: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    score = model.reward_wrapper.reward_fn

    def recording(obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        scores = score(obs, acts)
        scored.append((obs.copy(), acts.copy(), np.asarray(scores).copy()))
        return scores

    model.reward_wrapper.reward_fn = recording
    train = model.discriminator_trainer.train
    offline: list[np.ndarray] = []

    def scoring_then_training(obs: np.ndarray, acts: np.ndarray, windows: np.ndarray | None = None) -> dict[str, float]:
        # before the update: the discriminator that gave this rollout's rewards scores the buffer's windows
        offline.append(model.discriminator.predict_scores(obs[windows], acts[windows]))
        return train(obs, acts, windows)

    model.discriminator_trainer.train = scoring_then_training  # type: ignore[method-assign]
    crossed = mid_rollout_starts = 0
    for iteration in range(3):
        scored.clear()
        model.learn(8 * 4, reset_num_timesteps=iteration == 0)
        rows_obs, rows_acts, windows = model._policy_windows()
        online_obs = np.concatenate([o for o, _, _ in scored])
        online_acts = np.concatenate([a for _, a, _ in scored])
        assert np.array_equal(rows_obs[windows], online_obs)  # the same windows, bit for bit
        assert np.array_equal(rows_acts[windows], online_acts)
        np.testing.assert_allclose(offline[-1], np.concatenate([s for _, _, s in scored]), rtol=1e-5, atol=1e-6)
        starts = model.rollout_buffer.episode_starts
        crossed += int((~starts[0].astype(bool)).sum())  # slots whose first windows reach into the previous rollout
        mid_rollout_starts += int(starts[1:].sum())
    assert crossed > 0 and mid_rollout_starts > 0
    assert model.logger.name_to_value["disc/loss"] == model.logger.name_to_value["disc/loss"]  # logged, finite
    assert np.isfinite(model.logger.name_to_value["diag/disc_accel_sensitivity"])


def _short_run(scene, demos, **kwargs):  # type: ignore[no-untyped-def]
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, **TINY, **kwargs)
    model.set_logger(configure(None, []))
    model.learn(2 * 8 * 4)
    return model


def test_sequence_length_1_is_the_per_pair_discriminator_bit_for_bit(scene, demos) -> None:
    default = _short_run(scene, demos)
    one = _short_run(scene, demos, discriminator_sequence_length=1)
    assert np.array_equal(default.rollout_buffer.rewards, one.rollout_buffer.rewards)
    for key in ("disc/loss", "disc/gradient_penalty", "disc/wasserstein", "train/value_loss", "train/policy_objective"):
        assert default.logger.name_to_value[key] == one.logger.name_to_value[key], key
    for a, b in zip(default.discriminator.state_dict().values(), one.discriminator.state_dict().values(), strict=True):
        assert th.equal(a, b)
    assert default.discriminator.gru is None and default.reward_wrapper.sequence_length == 1


# ----------------------------------------------------------------------------------------------------------------------
# the network
def test_window_gru_is_nn_gru() -> None:
    gru = WindowGRU(5, 7)
    reference = th.nn.GRU(5, 7, batch_first=True)
    with th.no_grad():
        for name in ("weight_ih", "weight_hh", "bias_ih", "bias_hh"):
            getattr(reference, f"{name}_l0").copy_(getattr(gru, name))
    x = th.randn(4, 6, 5, generator=th.Generator().manual_seed(0))
    _, h = reference(x)
    th.testing.assert_close(gru(x), h[0], rtol=1e-5, atol=1e-6)


def test_a_window_score_depends_on_earlier_pairs_and_its_penalty_spans_the_window() -> None:
    disc = WGANGPDiscriminator(3, 2, net_arch=(8,), dropout=0.0, sequence_length=4, gru_hidden_size=6)
    obs, acts = np.zeros((2, 4, 3), np.float32), np.zeros((2, 4, 2), np.float32)
    obs[1, 0] = 1.0  # only the oldest pair differs
    scores = disc.predict_scores(obs, acts)
    assert scores[0] != scores[1]
    with pytest.raises(ValueError, match=r"windows obs \(n, 4, 3\)"):
        disc.predict_scores(obs[:, 0], acts[:, 0])
    expert, generated = th.randn(5, 4, 5), th.randn(5, 4, 5)
    penalty = gradient_penalty(disc, expert, generated, alpha=0.5)
    penalty.backward()  # twice differentiable through the GRU
    assert disc.gru is not None and disc.gru.weight_hh.grad is not None and disc.gru.weight_hh.grad.abs().sum() > 0


def test_a_flat_window_is_an_mlp_on_the_pairs_side_by_side() -> None:
    disc = WGANGPDiscriminator(3, 2, net_arch=(8,), dropout=0.0, sequence_length=4, window_encoder="flat")
    assert disc.gru is None and disc.net[0].in_features == 4 * 5
    obs, acts = np.zeros((2, 4, 3), np.float32), np.zeros((2, 4, 2), np.float32)
    obs[1, 0] = 1.0  # only the oldest pair differs
    scores = disc.predict_scores(obs, acts)
    assert scores[0] != scores[1]
    flat = th.as_tensor(np.concatenate([obs, acts], axis=-1)).flatten(1)
    th.testing.assert_close(th.as_tensor(scores), disc.net(flat).squeeze(-1).detach())
    with pytest.raises(ValueError, match="window_encoder must be one of gru, flat, got 'lstm'"):
        WGANGPDiscriminator(3, 2, sequence_length=4, window_encoder="lstm")


def _sliding_windows(n: int, length: int) -> np.ndarray:
    """(n, length) windows of consecutive rows ending at each row, the first row repeated at the front."""
    return np.stack([np.maximum(np.arange(n) - k, 0) for k in range(length - 1, -1, -1)], axis=1)


def test_a_flat_window_is_trained_by_hand_as_autograd_trains_it(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(0)
    expert = rng.normal(1.0, 1.0, (300, 3)).astype(np.float32), rng.uniform(-1, 1, (300, 2)).astype(np.float32)
    batches = [
        (rng.normal(-1.0, 1.0, (n, 3)).astype(np.float32), rng.uniform(-1, 1, (n, 2)).astype(np.float32)) for n in (200, 150)
    ]
    calls: list[int] = []
    real = discriminator_trainer_module._relu_mlp_update_grads
    monkeypatch.setattr(
        discriminator_trainer_module, "_relu_mlp_update_grads", lambda *a, **k: calls.append(1) or real(*a, **k)
    )
    results = {}
    for fused in (True, False):
        th.manual_seed(7)
        disc = WGANGPDiscriminator(3, 2, net_arch=(16, 16), sequence_length=4, window_encoder="flat")
        disc.fit_input_normalization(*expert)
        trainer = DiscriminatorTrainer(
            disc, *expert, expert_windows=_sliding_windows(300, 4), n_epochs=2, batch_size=64, device="cpu", seed=0
        )
        trainer.fused_relu_gradients = fused
        stats = [trainer.train(o, a, gen_windows=_sliding_windows(len(o), 4)) for o, a in batches]
        results[fused] = stats, th.cat([p.detach().flatten() for p in disc.parameters()])
    assert len(calls) == 2 * (7 + 5)  # 2 epochs x ceil(200 / 32) updates, then 2 x ceil(150 / 32)
    (stats_fused, params_fused), (stats_ref, params_ref) = results[True], results[False]
    th.testing.assert_close(params_fused, params_ref, rtol=1e-5, atol=1e-6)
    for fused_call, ref_call in zip(stats_fused, stats_ref, strict=True):
        for key, value in ref_call.items():
            assert fused_call[key] == pytest.approx(value, rel=1e-5, abs=1e-6), key


def test_replay_memory_keeps_windows_per_iteration() -> None:
    replay = PolicySampleReplay(2)
    for n in (3, 4, 5):
        rows = np.full((n, 2), float(n), np.float32)
        replay.add(rows, rows[:, :1], windows=np.stack([np.arange(n), np.arange(n)], axis=1))
    obs, _ = replay.arrays()
    windows = replay.windows()
    assert windows.shape == (9, 2) and np.array_equal(obs[windows[:, 0], 0], [4.0] * 4 + [5.0] * 5)
    restored = PolicySampleReplay(2)
    restored.set_state(replay.get_state())
    assert np.array_equal(restored.windows(), windows)
    with pytest.raises(ValueError, match="windows in every iteration or in none"):
        replay.add(obs[:2], obs[:2, :1])


# ----------------------------------------------------------------------------------------------------------------------
# the option: saved, checked, refused where it cannot work
@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("cls", [PSGAIL, GAIL, RAIL], ids=lambda c: c.__name__)
def test_save_load_and_checkpoint_keep_the_length(cls, scene, demos, tmp_path) -> None:  # type: ignore[no-untyped-def]
    model = cls("MlpGruPolicy", make_env(scene), demos, discriminator_sequence_length=4, **TINY)
    model.save(tmp_path / "m.zip")
    loaded = cls.load(tmp_path / "m.zip", make_env(scene), demonstrations=demos)
    assert loaded.discriminator_sequence_length == 4 and loaded.discriminator.sequence_length == 4
    assert loaded.reward_wrapper.sequence_length == 4 and loaded.discriminator_trainer._expert_windows.shape[1] == 4
    for a, b in zip(model.discriminator.state_dict().values(), loaded.discriminator.state_dict().values(), strict=True):
        assert th.equal(a, b)
    model.set_logger(configure(None, []))
    model.learn(8 * 4)
    save_checkpoint(model, tmp_path / "ckpt")
    resumed = load_checkpoint(tmp_path / "ckpt", make_env(scene), demos)
    assert resumed.discriminator_sequence_length == 4
    assert np.array_equal(resumed.reward_wrapper._window_obs, model.reward_wrapper._window_obs)
    assert np.array_equal(resumed.discriminator_trainer.replay.windows(), model.discriminator_trainer.replay.windows())


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_save_and_load_keep_a_flat_window(scene, demos, tmp_path) -> None:  # type: ignore[no-untyped-def]
    flat = {"window_encoder": "flat"}
    model = PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_sequence_length=3, discriminator_kwargs=flat, **TINY)
    model.save(tmp_path / "m.zip")
    loaded = PSGAIL.load(tmp_path / "m.zip", make_env(scene), demonstrations=demos)
    assert loaded.discriminator.window_encoder == "flat" and loaded.discriminator.gru is None
    for a, b in zip(model.discriminator.state_dict().values(), loaded.discriminator.state_dict().values(), strict=True):
        assert th.equal(a, b)


@pytest.mark.parametrize("bad", [0, -2, 2.5, True, "3", None])
def test_a_bad_length_is_refused_by_name(bad, scene, demos) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ValueError, match="discriminator_sequence_length must be an integer >= 1"):
        PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_sequence_length=bad, **TINY)


def test_what_windows_cannot_work_with_is_refused(scene, demos) -> None:
    obs, acts = demonstration_arrays(demos)
    with pytest.raises(ValueError, match="discriminator_sequence_length=3 needs the demonstrations as tracks"):
        PSGAIL("MlpGruPolicy", make_env(scene), (obs, acts), discriminator_sequence_length=3, **TINY)
    with pytest.raises(ValueError, match=r"discriminator_kwargs\['sequence_length'\] is set by discriminator_sequence_length"):
        PSGAIL("MlpGruPolicy", make_env(scene), demos, discriminator_kwargs={"sequence_length": 3}, **TINY)
    with pytest.raises(ValueError, match=r"reward_kwargs\['sequence_length'\]"):
        PSGAIL("MlpGruPolicy", make_env(scene), demos, reward_kwargs={"sequence_length": 3}, **TINY)
    trainer_kwargs = {**TINY["discriminator_trainer_kwargs"], "dropout_rng": "pcg64"}  # type: ignore[dict-item]
    model = PSGAIL(
        "MlpGruPolicy",
        make_env(scene),
        demos,
        discriminator_sequence_length=3,
        **{**TINY, "discriminator_trainer_kwargs": trainer_kwargs},
    )
    with pytest.raises(ValueError, match=r"dropout_rng='pcg64'.*a GRU over windows always is"):
        model.learn(8 * 4)


def test_the_wrapper_fills_a_new_episode_with_its_first_pair_and_records_windows(scene) -> None:
    from sb3_psgail.adversarial import VecDiscriminatorReward

    env = make_env(scene)
    seen: list[np.ndarray] = []

    def last_accel(obs: np.ndarray, acts: np.ndarray) -> np.ndarray:
        seen.append(acts[..., 0].copy())  # (num_envs, L)
        return acts[:, -1, 0].astype(np.float64)

    wrapper = VecDiscriminatorReward(env, last_accel, sequence_length=3, normalize_reward=False, record_samples=True)
    wrapper.reset()
    for step in range(3):
        wrapper.step_async(np.full((4, 2), 0.1 * (step + 1), np.float32))
        wrapper.step_wait()
    assert np.allclose(seen[0], 0.1) and np.allclose(seen[1], [0.1, 0.1, 0.2]) and np.allclose(seen[2], [0.1, 0.2, 0.3])
    obs, acts = wrapper.pop_samples()
    assert obs.shape == (12, 3, env.observation_space.shape[0]) and acts.shape == (12, 3, 2)
    history_obs, history_acts = wrapper.window_history()
    assert history_obs.shape == (2, 4, obs.shape[-1]) and history_acts.shape == (2, 4, 2)
    assert np.allclose(history_acts[..., 0], [[0.2], [0.3]])
    with pytest.raises(ValueError, match="sequence_length=4 pairs, the wrapper was given sequence_length=3"):
        VecDiscriminatorReward(env, WGANGPDiscriminator(obs.shape[-1], 2, sequence_length=4), sequence_length=3)
    with pytest.raises(ValueError, match="sequence_length must be an integer >= 1"):
        VecDiscriminatorReward(env, last_accel, sequence_length=0)
