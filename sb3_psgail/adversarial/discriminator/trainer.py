"""The loop that trains the WGAN-GP discriminator once per policy iteration, and the statistics it records."""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.logger import Logger
from stable_baselines3.common.utils import get_device
from torch import nn

from sb3_psgail.adversarial.discriminator.fused_gradients import _relu_mlp_layers, _relu_mlp_update_grads, _workspace_buffer
from sb3_psgail.adversarial.discriminator.network import WGANGPDiscriminator, _check_samples, gradient_penalty
from sb3_psgail.adversarial.sample_memory import PolicySampleReplay
from sb3_psgail.adversarial.sequences import check_windows


@contextlib.contextmanager
def _float32_matmul_precision(precision: str | None) -> Iterator[None]:
    """Set ``th.set_float32_matmul_precision(precision)`` inside the block and restore the previous value (None: no-op).

    :param precision: "highest", "high" or "medium", or None
    """
    if precision is None:
        yield
        return
    if precision not in ("highest", "high", "medium"):
        raise ValueError(f"matmul_precision must be 'highest', 'high', 'medium' or None, got {precision!r}")
    previous = th.get_float32_matmul_precision()
    th.set_float32_matmul_precision(precision)
    try:
        yield
    finally:
        th.set_float32_matmul_precision(previous)


def discriminator_optimizer_kwargs(
    optimizer_class: type[th.optim.Optimizer], optimizer_kwargs: dict[str, Any] | None
) -> dict[str, Any]:
    """Keyword arguments of the discriminator optimizer: ``lr`` 4e-4 unless given, and ``foreach=True`` for Adam unless given.

    Adam's multi-tensor (``foreach``) step is torch's default on CUDA only; on CPU it computes the same parameters
    bit for bit as the per-tensor loop (``tests/adversarial/test_critic.py``) with fewer kernel launches
    (``benchmarks/results/critic_speed/``), so it is asked for on every device.

    :param optimizer_class: the optimizer class
    :param optimizer_kwargs: what the user gave (None: nothing)
    :return: the keyword arguments to build the optimizer with
    """
    kwargs = {"lr": 4e-4, **(optimizer_kwargs or {})}
    if optimizer_class is th.optim.Adam:
        kwargs.setdefault("foreach", True)
    return kwargs


@th.no_grad()
def _clip_grad_norm(grads: list[th.Tensor], max_norm: float | None) -> th.Tensor:
    """Global L2 norm of ``grads`` and, with ``max_norm``, the gradients scaled in place to at most that norm.

    The same operations as ``th.nn.utils.clip_grad_norm_`` on one device and dtype (``_foreach_norm``, the norm of
    the stacked norms, ``min(max_norm / (norm + 1e-6), 1)``, ``_foreach_mul_``), so the same bits, without its
    per-call grouping of the tensors by device and dtype. ``max_norm=None`` skips the multiplication by 1.

    :param grads: the parameter gradients, all on one device with one dtype
    :param max_norm: clip to this global norm (None: no clipping)
    :return: scalar norm before clipping
    """
    total_norm = th.linalg.vector_norm(th.stack(th._foreach_norm(grads, 2.0)), 2.0)
    if max_norm is not None:
        th._foreach_mul_(grads, th.clamp(max_norm / (total_norm + 1e-6), max=1.0))
    return total_norm


def compute_discriminator_stats(
    scores_expert: th.Tensor, scores_gen: th.Tensor, penalty: th.Tensor, loss: th.Tensor, grad_norm: th.Tensor
) -> dict[str, th.Tensor]:
    """Statistics of one discriminator update, as detached tensors (kept on the device: no sync per update).

    :param scores_expert: (half_batch,) scores of the expert half
    :param scores_gen: (half_batch,) scores of the policy half
    :param penalty: scalar gradient penalty, without λ
    :param loss: scalar total loss
    :param grad_norm: scalar L2 norm of the parameter gradients before clipping
    :return: ``discriminator/...`` key -> scalar tensor
    """
    expert_mean, gen_mean = scores_expert.detach().mean(), scores_gen.detach().mean()
    return {
        "disc/loss": loss.detach(),
        "disc/gradient_penalty": penalty.detach(),
        "disc/wasserstein": expert_mean - gen_mean,
        "disc/score_expert_mean": expert_mean,
        "disc/score_gen_mean": gen_mean,
        "disc/grad_norm": grad_norm.detach(),
    }


#: Discriminator epochs per policy iteration by default
DEFAULT_N_EPOCHS = 10
#: The default of the models saved before :data:`DEFAULT_N_EPOCHS` was recorded in every save (they trained with 40)
LEGACY_DEFAULT_N_EPOCHS = 40


class DiscriminatorTrainer:
    """Trains a :class:`WGANGPDiscriminator` once per policy iteration on expert data and replayed policy samples.

    Paper: https://arxiv.org/abs/1803.01044 (PS-GAIL, discriminator paragraph of the experiments)
    Code: https://github.com/sisl/hgail (``Critic.train``, ``CriticDataset.batches``)

    **What an epoch is.** As in the original ``CriticDataset``: one epoch is as many updates as it takes to see as
    many policy samples as the current iteration brought, ``ceil(num_new / (batch_size / 2))`` updates. Each
    update uses ``batch_size / 2`` policy pairs drawn uniformly, with replacement, from the union of the replay
    memory (the last ``n_replay_iterations`` iterations) and ``batch_size / 2`` expert pairs taken in order from a
    shuffled copy of the expert data, reshuffled whenever it runs out. With 10 000 new samples and the default batch
    of 2000 that is 10 updates per epoch, 400 per :meth:`train` call. The discriminator is in ``train()`` mode (dropout on)
    during the updates and is left in ``eval()`` mode afterwards, ready to score rewards.

    Cost: the default hand-written gradients take less CPU time per update than autograd and the double backward
    (``benchmarks/results/critic_update/``). Of the hand-written update's CPU time
    (``benchmarks/results/critic_speed/``), about half is matrix products and a quarter torch's CPU generator drawing
    the 960 000 dropout uniforms. ``dropout_rng="pcg64"`` (same distribution, another stream) and
    ``compute_dtype="bfloat16"`` (changes the maths) cut those; ``n_batches_per_epoch`` and ``matmul_precision`` trade
    fidelity for speed too (``benchmarks/results/critic_options/critic_options.json``,
    ``critic_options/critic_options_dtype_rng.json``).

    Per update: the loss in the module docstring, ``loss.backward()``, gradient clipping to a global norm of
    ``max_grad_norm`` (the original code's ``critic_grad_rescale = 40``), one optimizer step.

    Reproducibility: given ``seed``, the batches, the interpolation coefficients and the dropout masks are the same
    from run to run (bitwise on CPU). Dropout draws from torch's global generator, so each :meth:`train` call forks
    it and seeds it from this trainer's generator, then restores it: training does not disturb anyone else's
    random stream. With ``dropout_rng="pcg64"`` the masks come from a numpy PCG64 stream seeded from the same
    generator, equally reproducible.

    :param discriminator: the discriminator to train; moved to ``device``
    :param expert_obs: (num_expert, obs_dim) expert observations (raw features: the discriminator normalises them)
    :param expert_acts: (num_expert, act_dim) expert actions, in the policy's [-1, 1] units
    :param n_epochs: epochs per :meth:`train` call (40 in PS-GAIL; 10 here: at an equal CPU budget they reach the same
        validation RMSE sooner, ``benchmarks/results/iteration_defaults/``)
    :param n_batches_per_epoch: updates per epoch; None (default) sizes the epoch as the original does, from the
        number of new samples (see above). A fixed small number trades fidelity for speed: the cost of a call is
        ``n_epochs * n_batches_per_epoch`` updates
    :param batch_size: pairs per update, half expert and half policy (2000; the original code's ``critic_batch_size``
        of 1000 is the size of each half)
    :param gp_weight: λ, the weight of the gradient penalty (2 in PS-GAIL)
    :param optimizer_class: optimizer class (Adam in the paper text, RMSprop in the original code)
    :param optimizer_kwargs: optimizer keyword arguments; ``lr`` defaults to 4e-4
    :param max_grad_norm: clip the global gradient norm to this value (None: no clipping)
    :param n_replay_iterations: policy iterations kept in the replay memory (3; 1 trains on the latest samples only)
    :param action_space: if given, policy actions are clipped to its bounds before training (the env applies the
        clipped action and :class:`~sb3_psgail.adversarial.reward_wrapper.VecDiscriminatorReward` scores it; SB3's rollout
        buffer stores the unclipped Gaussian sample), and expert actions outside the bounds raise a ValueError
    :param device: torch device ("auto": CUDA when available)
    :param seed: seed of the trainer's generator (None: nondeterministic)
    :param logger: SB3 logger to record the statistics to, one mean per :meth:`train` call
    :param dropout_rng: where the hand-written ReLU path draws its dropout keep masks: ``"torch"`` (default) torch's
        global generator (forked and seeded per call, the same masks as the autograd path), or ``"pcg64"`` numpy's
        PCG64 raw bits seeded from this trainer's generator, compared with a 24-bit threshold (the resolution of a
        float32 uniform): the same Bernoulli(1 - p) distribution exactly, another random stream, about 3x cheaper to
        draw on CPU (``benchmarks/results/critic_speed/critic_speed.json``). Training stays reproducible given ``seed``
    :param compute_dtype: dtype of the operands of the hand-written path's matrix products, its activations and
        masks: None (default, the parameters' dtype: exact) or ``"bfloat16"`` (bf16 units, e.g. AMX on recent Xeons; the
        parameters, Adam and the penalty's derivative stay float32, the gradients are rounded to bf16). THIS CHANGES THE
        MATHS, an opt-in; its effect on learning is measured in
        ``benchmarks/results/critic_options/critic_options.json``
    :param expert_windows: for a discriminator of windows (``sequence_length`` L > 1): (num_windows, L) row indices into
        the expert pairs, one window per pair (:func:`~sb3_psgail.adversarial.sequences.window_indices` over the
        tracks); the expert half of a batch is then drawn from the windows, and :meth:`train` takes the policy's
        windows (``gen_windows``)
    """

    def __init__(
        self,
        discriminator: WGANGPDiscriminator,
        expert_obs: np.ndarray,
        expert_acts: np.ndarray,
        *,
        n_epochs: int = DEFAULT_N_EPOCHS,
        n_batches_per_epoch: int | None = None,
        batch_size: int = 2000,
        gp_weight: float = 2.0,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        max_grad_norm: float | None = 40.0,
        n_replay_iterations: int = 3,
        action_space: spaces.Box | None = None,
        device: th.device | str = "auto",
        seed: int | None = None,
        logger: Logger | None = None,
        dropout_rng: str = "torch",
        compute_dtype: str | th.dtype | None = None,
        expert_windows: np.ndarray | None = None,
    ) -> None:
        if n_epochs < 1:
            raise ValueError(f"n_epochs must be >= 1, got {n_epochs}")
        if n_batches_per_epoch is not None and n_batches_per_epoch < 1:
            raise ValueError(f"n_batches_per_epoch must be >= 1 or None, got {n_batches_per_epoch}")
        if batch_size < 2 or batch_size % 2 != 0:
            raise ValueError(f"batch_size must be an even number >= 2 (half expert, half policy), got {batch_size}")
        if gp_weight < 0:
            raise ValueError(f"gp_weight must be >= 0, got {gp_weight}")
        if dropout_rng not in ("torch", "pcg64"):
            raise ValueError(f"dropout_rng must be 'torch' or 'pcg64', got {dropout_rng!r}")
        if isinstance(compute_dtype, str):
            if compute_dtype not in ("bfloat16", "float32"):
                raise ValueError(f"compute_dtype must be None, 'bfloat16' or 'float32', got {compute_dtype!r}")
            compute_dtype = getattr(th, compute_dtype)
        if compute_dtype not in (None, th.bfloat16, th.float32):
            raise ValueError(f"compute_dtype must be None, 'bfloat16' or 'float32', got {compute_dtype!r}")
        if max_grad_norm is not None and max_grad_norm <= 0:
            raise ValueError(f"max_grad_norm must be > 0 or None, got {max_grad_norm}")
        expert_obs, expert_acts = np.asarray(expert_obs), np.asarray(expert_acts)
        _check_samples(expert_obs, expert_acts, discriminator.observation_dim, discriminator.action_dim, "expert data")
        if len(expert_obs) == 0:
            raise ValueError("expert data is empty")
        if action_space is not None:
            outside = (expert_acts < action_space.low - 1e-6) | (expert_acts > action_space.high + 1e-6)
            if outside.any():
                row, col = np.argwhere(outside)[0]
                raise ValueError(
                    f"expert action {expert_acts[row, col]} at row {row}, column {col} is outside the action bounds "
                    f"[{action_space.low[col]}, {action_space.high[col]}] ({int(outside.any(axis=1).sum())} rows in all)"
                )
        self.n_epochs = n_epochs
        self.n_batches_per_epoch = n_batches_per_epoch
        self.batch_size = batch_size
        self.gp_weight = gp_weight
        self.max_grad_norm = max_grad_norm
        self.optimizer_class = optimizer_class
        self.optimizer_kwargs = dict(optimizer_kwargs or {})
        self.n_replay_iterations = n_replay_iterations
        self.seed = seed
        self.action_space = action_space
        self.logger = logger
        self.device = get_device(device)
        self.discriminator = discriminator.to(self.device)
        self.optimizer = optimizer_class(
            self.discriminator.parameters(), **discriminator_optimizer_kwargs(optimizer_class, optimizer_kwargs)
        )
        self.replay = PolicySampleReplay(n_replay_iterations)
        self.generator = th.Generator(device=self.device)
        if seed is None:
            self.generator.seed()
        else:
            self.generator.manual_seed(seed)
        self._dtype = self.discriminator.input_mean.dtype
        self._expert_inputs = th.as_tensor(
            np.concatenate([expert_obs, expert_acts], axis=1), dtype=self._dtype, device=self.device
        )  # (num_expert, input_dim)
        self.sequence_length = int(getattr(discriminator, "sequence_length", 1))
        #: (num_windows, L) expert windows as row indices into _expert_inputs (None: single pairs)
        self._expert_windows: th.Tensor | None = None
        if self.sequence_length > 1:
            if expert_windows is None:
                raise ValueError(
                    f"the discriminator scores windows of {self.sequence_length} pairs: pass expert_windows (num_windows, "
                    f"{self.sequence_length}), row indices into the expert pairs"
                )
            windows = check_windows(expert_windows, self.sequence_length, len(expert_obs), "expert_windows")
            self._expert_windows = th.as_tensor(windows, dtype=th.long, device=self.device)
        elif expert_windows is not None:
            raise ValueError("expert_windows are for a discriminator of windows (sequence_length > 1); this one scores pairs")
        self._expert_perm = th.empty(0, dtype=th.long, device=self.device)
        self._expert_pos = 0
        self._n_updates = 0
        self.dropout_rng = dropout_rng
        self.compute_dtype: th.dtype | None = compute_dtype
        # Intermediates of the hand-written update, reused across updates and calls (see _relu_mlp_update_grads).
        self._workspace: dict[str, th.Tensor] = {}

    @property
    def num_expert(self) -> int:
        """Number of expert samples drawn from: pairs, or windows for a discriminator of windows."""
        if self._expert_windows is not None:
            return self._expert_windows.shape[0]
        return self._expert_inputs.shape[0]

    @property
    def n_updates(self) -> int:
        """Discriminator updates done so far, over all :meth:`train` calls."""
        return self._n_updates

    def set_logger(self, logger: Logger) -> None:
        """Record the statistics of later :meth:`train` calls to ``logger``.

        :param logger: SB3 logger
        """
        self.logger = logger

    def _expert_indices(self, n: int) -> th.Tensor:
        """Next ``n`` indices of the shuffled expert data, reshuffling each time it runs out.

        :param n: number of indices
        :return: (n,) long tensor on the device
        """
        pieces = []
        while n > 0:
            if self._expert_pos >= len(self._expert_perm):
                self._expert_perm = th.randperm(self.num_expert, generator=self.generator, device=self.device)
                self._expert_pos = 0
            take = min(n, len(self._expert_perm) - self._expert_pos)
            pieces.append(self._expert_perm[self._expert_pos : self._expert_pos + take])
            self._expert_pos += take
            n -= take
        return th.cat(pieces)

    #: Train a ReLU-MLP discriminator with :func:`_relu_mlp_update_grads` (the same gradients as autograd up to rounding,
    #: faster on CPU: ``benchmarks/results/critic_update/``); False: autograd and the double backward, the
    #: reference formulation.
    fused_relu_gradients: bool = True
    #: ``th.set_float32_matmul_precision`` during the updates, restored afterwards; None (default) leaves torch's
    #: setting ("highest" unless changed). "medium" lets float32 matrix products run on bfloat16 units (AMX on recent
    #: CPUs: faster products, ~1e-2 relative error, but little less CPU per train call since the products are only part
    #: of it): this CHANGES THE MATHS, an opt-in; its cost and effect are in ``benchmarks/results/critic_options/``.
    matmul_precision: str | None = None

    def _autograd_update(
        self, x_expert: th.Tensor, x_gen: th.Tensor, alpha: th.Tensor
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Set the parameter gradients of one update through autograd (the reference formulation).

        :param x_expert: (half, input_dim) raw expert inputs, or (half, L, input_dim) windows
        :param x_gen: (half, input_dim) raw policy inputs, or (half, L, input_dim) windows
        :param alpha: (half, 1) interpolation coefficients of the gradient penalty
        :return: the (2 * half,) scores, expert first, the penalty without λ and the loss
        """
        half = x_expert.shape[0]
        # One forward pass for both halves; dropout masks stay independent per row.
        scores = self.discriminator(th.cat([x_expert, x_gen]))
        penalty = gradient_penalty(self.discriminator, x_expert, x_gen, alpha=alpha)
        loss = scores[half:].mean() - scores[:half].mean() + self.gp_weight * penalty
        loss.backward()
        return scores, penalty, loss

    def _relu_mlp_update(
        self,
        layers: tuple[list[tuple[nn.Linear, float]], nn.Linear],
        z: th.Tensor,
        alpha: th.Tensor,
        dropout_rng: np.random.Generator | None = None,
    ) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """Set the parameter gradients of one update by hand (:func:`_relu_mlp_update_grads`); see :meth:`_autograd_update`.

        :param layers: what :func:`_relu_mlp_layers` returned for the discriminator
        :param z: (2 * half, input_dim) normalised inputs, expert half first ((2 * half, L * input_dim): flat windows)
        :param alpha: (half, 1) interpolation coefficients of the gradient penalty
        :param dropout_rng: numpy generator of the dropout masks (``dropout_rng="pcg64"``), None: torch's
        :return: the (2 * half,) scores, expert first, the penalty without λ and the loss
        """
        hidden, output = layers
        half = z.shape[0] // 2
        with th.no_grad():
            grads, scores, penalty = _relu_mlp_update_grads(
                hidden,
                output,
                z,
                alpha,
                self.gp_weight,
                training=self.discriminator.training,
                dropout_rng=dropout_rng,
                compute_dtype=self.compute_dtype,
                workspace=self._workspace,
            )
            params = [p for linear, _ in hidden for p in (linear.weight, linear.bias)] + [output.weight, output.bias]
            for param, grad in zip(params, grads, strict=True):
                param.grad = grad
            loss = scores[half:].mean() - scores[:half].mean() + self.gp_weight * penalty
        return scores, penalty, loss

    def _normalize_in_place(self, inputs: th.Tensor) -> th.Tensor:
        """:meth:`WGANGPDiscriminator.normalize_inputs` written into ``inputs`` (the same operations, so the same values).

        :param inputs: (batch, input_dim) raw inputs, or (batch, L, input_dim) windows, overwritten
        :return: ``inputs``, now the normalised inputs ``z``
        """
        discriminator = self.discriminator
        inputs.sub_(discriminator.input_mean).div_(discriminator.input_std)
        return inputs.clamp_(-discriminator.input_clip, discriminator.input_clip)

    def train(self, gen_obs: np.ndarray, gen_acts: np.ndarray, gen_windows: np.ndarray | None = None) -> dict[str, float]:
        """Add one iteration of policy samples to the replay memory and train the discriminator for ``n_epochs`` epochs.

        :param gen_obs: (num_new, obs_dim) observations of the policy's latest rollout (raw features)
        :param gen_acts: (num_new, act_dim) actions taken at them
        :param gen_windows: a discriminator of windows only: (num_windows, L) row indices into ``gen_obs``, the windows
            to train on (see :func:`~sb3_psgail.adversarial.sequences.rollout_windows`); an epoch is then sized by
            ``num_windows``
        :return: ``discriminator/...`` key -> mean over this call's updates, measured on the training batches (dropout on)
            before each step; ``disc/n_updates`` is the running total
        """
        gen_obs, gen_acts = np.asarray(gen_obs), np.asarray(gen_acts)
        _check_samples(gen_obs, gen_acts, self.discriminator.observation_dim, self.discriminator.action_dim, "policy samples")
        if len(gen_obs) == 0:
            raise ValueError("policy samples are empty")
        if (gen_windows is None) != (self.sequence_length == 1):
            raise ValueError(
                f"the discriminator scores {'windows' if self.sequence_length > 1 else 'single pairs'}: gen_windows must be "
                f"{'given' if self.sequence_length > 1 else 'None'}"
            )
        if self.action_space is not None:
            # The env applies, and VecDiscriminatorReward scores, the clipped action: the discriminator must learn on the
            # same one.
            gen_acts = np.clip(gen_acts, self.action_space.low, self.action_space.high)
        self.replay.add(gen_obs, gen_acts, gen_windows)
        union_obs, union_acts = self.replay.arrays()
        gen_inputs = th.as_tensor(np.concatenate([union_obs, union_acts], axis=1), dtype=self._dtype, device=self.device)
        gen_windows_t = None if gen_windows is None else th.as_tensor(self.replay.windows(), device=self.device)
        num_new = len(gen_obs) if gen_windows is None else len(gen_windows)
        num_union = len(gen_inputs) if gen_windows_t is None else len(gen_windows_t)

        # Draw every index and interpolation coefficient of the call up front: fewer small kernel launches per update.
        half = self.batch_size // 2
        n_batches = self.n_batches_per_epoch if self.n_batches_per_epoch is not None else math.ceil(num_new / half)
        n_updates = self.n_epochs * n_batches
        gen_idx = th.randint(0, num_union, (n_updates, half), generator=self.generator, device=self.device)
        expert_idx = self._expert_indices(n_updates * half).view(n_updates, half)
        alphas = th.rand(n_updates, half, 1, generator=self.generator, device=self.device, dtype=self._dtype)
        dropout_seed = int(th.randint(0, 2**62, (1,), generator=self.generator, device=self.device).item())

        # A ReLU MLP (the default discriminator) is differentiated by hand, without autograd's double backward.
        relu_mlp = _relu_mlp_layers(self.discriminator) if self.fused_relu_gradients else None
        if relu_mlp is None and (self.dropout_rng != "torch" or self.compute_dtype not in (None, self._dtype)):
            windows = " (a GRU over windows always is)" if getattr(self.discriminator, "gru", None) is not None else ""
            raise ValueError(
                f"dropout_rng={self.dropout_rng!r} and compute_dtype={self.compute_dtype} need the hand-written path of a "
                "ReLU MLP discriminator (fused_relu_gradients and (Linear, ReLU[, dropout]) layers); this discriminator is "
                f"trained through autograd{windows}: leave them at 'torch' and None"
            )
        # dropout_rng="pcg64": a numpy stream seeded from the trainer's generator, so training stays reproducible.
        mask_rng = np.random.Generator(np.random.PCG64(dropout_seed)) if self.dropout_rng == "pcg64" else None
        fork_devices = [self.device] if self.device.type == "cuda" else []
        if relu_mlp is not None:
            hidden_layers, output_layer = relu_mlp
            relu_params = [p for linear, _ in hidden_layers for p in (linear.weight, linear.bias)]
            relu_params += [output_layer.weight, output_layer.bias]
            # (2 * half * L, input_dim) raw inputs, one pair per row, expert half first (L = 1 for single pairs)
            n_rows, width = 2 * half * self.sequence_length, gen_inputs.shape[1]
            rows = _workspace_buffer(self._workspace, "batch", (n_rows, width), gen_inputs.dtype, gen_inputs.device)
            batch = rows.view(2 * half, -1, width) if gen_windows_t is not None else rows
            # A subclass's own normalisation is called as it is.
            normalize_in_place = type(self.discriminator).normalize_inputs is WGANGPDiscriminator.normalize_inputs
        stats: list[dict[str, th.Tensor]] = []
        self.discriminator.train()
        with (
            th.random.fork_rng(devices=fork_devices, device_type=self.device.type),
            _float32_matmul_precision(self.matmul_precision),
        ):
            # Seed only the generator(s) that were forked, so that no other device's stream changes.
            th.random.default_generator.manual_seed(dropout_seed)
            if self.device.type == "cuda":
                with th.cuda.device(self.device):
                    th.cuda.manual_seed(dropout_seed)
            for update in range(n_updates):
                self.optimizer.zero_grad(set_to_none=True)
                if relu_mlp is not None:
                    # The batch is gathered straight into one buffer, expert half first, and normalised in place: the
                    # same values as normalize_inputs(cat([x_expert, x_gen])) without three temporaries per update.
                    expert_rows, gen_rows = expert_idx[update], gen_idx[update]
                    if self._expert_windows is not None and gen_windows_t is not None:  # a flat window's L rows, oldest first
                        expert_rows, gen_rows = self._expert_windows[expert_rows].view(-1), gen_windows_t[gen_rows].view(-1)
                    th.index_select(self._expert_inputs, 0, expert_rows, out=rows[: len(expert_rows)])
                    th.index_select(gen_inputs, 0, gen_rows, out=rows[len(expert_rows) :])
                    z = self._normalize_in_place(batch) if normalize_in_place else self.discriminator.normalize_inputs(batch)
                    z = z.reshape(2 * half, -1)  # (2 * half, L * input_dim): a window's pairs side by side
                    scores, penalty, loss = self._relu_mlp_update(relu_mlp, z, alphas[update], mask_rng)
                    # the same operations as clip_grad_norm_ (one device, one dtype), without its per-call grouping
                    grad_norm = _clip_grad_norm([p.grad for p in relu_params], self.max_grad_norm)  # type: ignore[misc]
                else:
                    if self._expert_windows is not None and gen_windows_t is not None:
                        # windows gathered from their rows: (half, L) indices -> (half, L, input_dim)
                        x_expert = self._expert_inputs[self._expert_windows[expert_idx[update]]]
                        x_gen = gen_inputs[gen_windows_t[gen_idx[update]]]
                    else:
                        # index_select: the same rows as x[idx], without advanced indexing's overhead on CPU.
                        x_expert = th.index_select(self._expert_inputs, 0, expert_idx[update])  # (half, input_dim)
                        x_gen = th.index_select(gen_inputs, 0, gen_idx[update])  # (half, input_dim)
                    scores, penalty, loss = self._autograd_update(x_expert, x_gen, alphas[update])
                    grad_norm = th.nn.utils.clip_grad_norm_(
                        self.discriminator.parameters(), self.max_grad_norm if self.max_grad_norm is not None else math.inf
                    )
                scores_expert, scores_gen = scores[:half], scores[half:]
                self.optimizer.step()
                stats.append(compute_discriminator_stats(scores_expert, scores_gen, penalty, loss, grad_norm))
        # Scoring rewards happens next, and it must be deterministic (no dropout).
        self.discriminator.eval()
        self._n_updates += n_updates

        # A single device -> host copy for the whole call.
        keys = list(stats[0])
        means = th.stack([th.stack([s[k] for s in stats]) for k in keys]).mean(dim=1).cpu().numpy()
        result = {key: float(value) for key, value in zip(keys, means, strict=True)}
        if not np.isfinite(means).all():
            raise FloatingPointError(
                f"discriminator training diverged: non-finite statistics {result} after {self._n_updates} updates "
                "(inputs were checked finite; try a lower learning rate or a smaller max_grad_norm)"
            )
        result["disc/n_updates"] = float(self._n_updates)
        if self.logger is not None:
            for key, value in result.items():
                self.logger.record(key, value, exclude="tensorboard" if key == "disc/n_updates" else None)
        return result

    def state_dict(self) -> dict[str, Any]:
        """Discriminator, optimizer, update counter and generator state, for ``th.save`` (the replay memory is not saved).

        :return: state dictionary
        """
        return {
            "discriminator": self.discriminator.state_dict(),
            "optimizer": self.optimizer.state_dict(),
            "n_updates": self._n_updates,
            "generator": self.generator.get_state(),
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` returned.

        :param state: state dictionary
        """
        self.discriminator.load_state_dict(state["discriminator"])
        self.optimizer.load_state_dict(state["optimizer"])
        self._n_updates = int(state["n_updates"])
        self.generator.set_state(state["generator"])
        self._expert_perm = th.empty(0, dtype=th.long, device=self.device)
        self._expert_pos = 0

    def training_state(self) -> dict[str, Any]:
        """What the next :meth:`train` call draws from beyond :meth:`state_dict`: the replay memory, the position in
        the shuffled expert data and the generator, so that a resumed training continues exactly (on CPU tensors).

        :return: picklable state for :meth:`set_training_state`
        """
        return {
            "replay": self.replay.get_state(),
            "expert_perm": self._expert_perm.cpu(),
            "expert_pos": self._expert_pos,
            "generator": self.generator.get_state(),
            "n_updates": self._n_updates,
        }

    def set_training_state(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`training_state` returned (the expert data must be the same as when it was taken).

        :param state: state dictionary
        """
        perm = state["expert_perm"]
        if len(perm) not in (0, self.num_expert):
            raise ValueError(
                f"the saved discriminator trainer state was taken over {len(perm)} expert pairs, this trainer has "
                f"{self.num_expert}: "
                "give the same demonstrations to resume exactly"
            )
        self.replay.set_state(state["replay"])
        self._expert_perm = perm.to(self.device)
        self._expert_pos = int(state["expert_pos"])
        self.generator.set_state(state["generator"])
        self._n_updates = int(state["n_updates"])
