"""GRU actor-critic policy: a GRU variant of sb3-contrib's :class:`RecurrentActorCriticPolicy`.

The policy of the PS-GAIL paper is a 64-unit GRU fed straight with the observation, followed by a diagonal Gaussian
head whose log-std is a learned, state-independent parameter. The original code's baseline is a (32, 32) MLP on the
raw observation; a recurrent value function is available as an option.

**How the GRU fits contrib's recurrent plumbing.** ``RNNStates``, ``RecurrentRolloutBuffer`` and
``RecurrentActorCriticPolicy.predict`` carry LSTM ``(h, c)`` pairs. We keep that format: the GRU hidden state travels
as ``h`` and ``c`` is always zeros (it is returned as zeros and ignored on input). This costs one extra zero array per
stored step and lets every contrib helper work unchanged. The GRU modules live in the attributes contrib reads
(``lstm_actor``, ``lstm_critic``), so contrib's ``forward``, ``get_distribution``, ``predict_values``,
``evaluate_actions`` and ``predict`` are reused as they are; only ``_process_sequence`` is replaced.
"""

import itertools
from typing import Any

import numpy as np
import torch as th
from gymnasium import spaces
from sb3_contrib.common.recurrent.policies import RecurrentActorCriticPolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, FlattenExtractor, MlpExtractor, create_mlp
from stable_baselines3.common.type_aliases import Schedule
from stable_baselines3.common.utils import get_device
from torch import nn

from sb3_psgail.common.recurrent.gru import gru_sequence


class GruMlpExtractor(MlpExtractor):
    """
    Policy and value MLPs whose inputs may differ in width.

    SB3's :class:`MlpExtractor` feeds one feature vector to both heads. Here the policy head reads the GRU output while
    a feedforward value head reads the raw observation features, so the two input widths differ.
    ``forward(features)`` is therefore only valid when both widths are equal; recurrent policies call
    ``forward_actor`` and ``forward_critic`` separately.

    :param actor_input_dim: width of the policy head's input (the GRU hidden size)
    :param critic_input_dim: width of the value head's input (features dim, or GRU hidden size for a recurrent critic)
    :param net_arch: ``dict(pi=[...], vf=[...])`` hidden layer sizes, or one list used for both
    :param activation_fn: activation after each hidden layer
    :param device: PyTorch device
    """

    def __init__(
        self,
        actor_input_dim: int,
        critic_input_dim: int,
        net_arch: list[int] | dict[str, list[int]],
        activation_fn: type[nn.Module],
        device: th.device | str = "auto",
    ) -> None:
        if isinstance(net_arch, dict):
            pi_layers, vf_layers = list(net_arch.get("pi", [])), list(net_arch.get("vf", []))
        else:
            pi_layers = vf_layers = list(net_arch)
        # The parent builds the policy net; its (empty) value net is replaced below with one of the right input width.
        super().__init__(actor_input_dim, net_arch={"pi": pi_layers, "vf": []}, activation_fn=activation_fn, device=device)
        self.value_net = nn.Sequential(*create_mlp(critic_input_dim, 0, vf_layers, activation_fn)).to(get_device(device))
        self.latent_dim_vf = vf_layers[-1] if vf_layers else critic_input_dim


class GruActorCriticPolicy(RecurrentActorCriticPolicy):
    """
    Recurrent actor-critic policy with a GRU actor, for RecurrentTRPO (and any algorithm using contrib's recurrent API).

    Layout with the defaults: ``obs -> GRU(64) -> Linear -> mean``, a learned state-independent ``log_std``, and a
    value function ``obs -> MLP(32, 32, tanh) -> Linear -> value`` that is not recurrent. The GRU hidden state is
    carried as the ``h`` of contrib's ``(h, c)`` pairs; ``c`` stays zero (see the module docstring).

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule of the optimizer (used for the value function by RecurrentTRPO)
    :param net_arch: hidden layers after the GRU (``pi``) and of the value MLP (``vf``);
        default ``dict(pi=[], vf=[32, 32])``, i.e. the GRU output goes straight to the Gaussian head
    :param activation_fn: Activation function of the MLP layers (tanh, as in SB3's actor-critic policies)
    :param ortho_init: Whether to use orthogonal initialization for the linear layers (the GRU keeps PyTorch's init)
    :param log_std_init: Initial value of the log standard deviation
    :param squash_output: Whether to squash the output using a tanh function (SB3's gSDE-only option; see
        ``squash_actions`` for a bounded Gaussian policy)
    :param squash_actions: Act with ``tanh`` of the Gaussian sample (a tanh-squashed Gaussian) instead of clipping
        it to the action space, which must then be [-1, 1]. Log-probabilities, KL and the trust region stay those of
        the Gaussian sample, which is what the buffer stores; the change of variables cancels in every likelihood
        ratio, so TRPO's maths is exact. Only ``predict`` and the env see the squashed action
    :param features_extractor_class: Features extractor; the default flattens the observation, so it is fed straight in
    :param features_extractor_kwargs: Keyword arguments to pass to the features extractor
    :param share_features_extractor: If True, actor and critic read one features extractor. Its parameters then
        belong to the actor: RecurrentTRPO moves them only in the trust-region step, never in the critic step.
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    :param optimizer_class: The optimizer to use, ``th.optim.Adam`` by default
    :param optimizer_kwargs: Additional keyword arguments, excluding the learning rate, to pass to the optimizer
    :param gru_hidden_size: Number of hidden units of each GRU layer
    :param n_gru_layers: Number of GRU layers
    :param enable_critic_gru: If True the value function gets its own GRU (same size as the actor's) in front of
        its MLP; if False (default) the value MLP reads the observation features directly
    :param gru_kwargs: Additional keyword arguments for ``nn.GRU``
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Space,
        lr_schedule: Schedule,
        net_arch: list[int] | dict[str, list[int]] | None = None,
        activation_fn: type[nn.Module] = nn.Tanh,
        ortho_init: bool = True,
        log_std_init: float = 0.0,
        squash_output: bool = False,
        features_extractor_class: type[BaseFeaturesExtractor] = FlattenExtractor,
        features_extractor_kwargs: dict[str, Any] | None = None,
        share_features_extractor: bool = True,
        normalize_images: bool = True,
        optimizer_class: type[th.optim.Optimizer] = th.optim.Adam,
        optimizer_kwargs: dict[str, Any] | None = None,
        gru_hidden_size: int = 64,
        n_gru_layers: int = 1,
        enable_critic_gru: bool = False,
        gru_kwargs: dict[str, Any] | None = None,
        squash_actions: bool = False,
    ):
        if gru_hidden_size < 1 or n_gru_layers < 1:
            raise ValueError(f"gru_hidden_size and n_gru_layers must be >= 1, got {gru_hidden_size} and {n_gru_layers}")
        if net_arch is None:
            net_arch = {"pi": [], "vf": [32, 32]}
        if squash_actions and not (
            isinstance(action_space, spaces.Box)
            and np.allclose(action_space.low, -1.0)
            and np.allclose(action_space.high, 1.0)
        ):
            raise ValueError(f"squash_actions=True needs a Box action space with bounds [-1, 1], got {action_space}")
        self.squash_actions = squash_actions
        # Read by _build_mlp_extractor, which the parent constructor calls before this constructor resumes.
        self.enable_critic_gru = enable_critic_gru
        self.gru_kwargs = dict(gru_kwargs or {})
        if self.gru_kwargs.get("batch_first", False):
            raise ValueError("gru_kwargs: batch_first=True is not supported, sequences are processed time-major")
        super().__init__(
            observation_space,
            action_space,
            lr_schedule,
            net_arch=net_arch,
            activation_fn=activation_fn,
            ortho_init=ortho_init,
            use_sde=False,
            log_std_init=log_std_init,
            squash_output=squash_output,
            features_extractor_class=features_extractor_class,
            features_extractor_kwargs=features_extractor_kwargs,
            share_features_extractor=share_features_extractor,
            normalize_images=normalize_images,
            optimizer_class=optimizer_class,
            optimizer_kwargs=optimizer_kwargs,
            lstm_hidden_size=gru_hidden_size,
            n_lstm_layers=n_gru_layers,
            shared_lstm=False,
            enable_critic_lstm=False,
        )
        self.gru_hidden_size = gru_hidden_size
        self.n_gru_layers = n_gru_layers
        # Replace contrib's LSTM (built by the parent) with a GRU in the same attribute, so that contrib's forward,
        # get_distribution, predict_values and predict route through our _process_sequence.
        self.lstm_actor = nn.GRU(self.features_dim, gru_hidden_size, num_layers=n_gru_layers, **self.gru_kwargs)  # type: ignore[assignment]
        if enable_critic_gru:
            self.lstm_critic = nn.GRU(self.features_dim, gru_hidden_size, num_layers=n_gru_layers, **self.gru_kwargs)  # type: ignore[assignment]
            self.critic = None
        else:
            # Contrib's feedforward critic is a Linear(features_dim, hidden) in front of the MLP; ours is the MLP alone,
            # as in the original (32, 32) baseline, so the critic "projection" is the identity.
            self.critic = nn.Identity()  # type: ignore[assignment]
        # The parent built its optimizer over the discarded LSTM; rebuild it over the final parameters.
        self.optimizer = self.optimizer_class(self.parameters(), lr=lr_schedule(1), **self.optimizer_kwargs)  # type: ignore[call-arg]

    def _build_mlp_extractor(self) -> None:
        """Build the policy MLP on the GRU output and the value MLP on the features (or on the critic GRU)."""
        critic_input_dim = self.lstm_output_dim if self.enable_critic_gru else self.features_dim
        self.mlp_extractor = GruMlpExtractor(
            self.lstm_output_dim,
            critic_input_dim,
            net_arch=self.net_arch,
            activation_fn=self.activation_fn,
            device=self.device,
        )

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in ("use_sde", "full_std", "use_expln"):
            data.pop(key, None)
        data.update(
            share_features_extractor=self.share_features_extractor,
            gru_hidden_size=self.gru_hidden_size,
            n_gru_layers=self.n_gru_layers,
            enable_critic_gru=self.enable_critic_gru,
            gru_kwargs=self.gru_kwargs,
            squash_actions=self.squash_actions,
        )
        return data

    def _predict(  # type: ignore[override]
        self,
        observation: th.Tensor,
        lstm_states: tuple[th.Tensor, th.Tensor],
        episode_starts: th.Tensor,
        deterministic: bool = False,
    ) -> tuple[th.Tensor, tuple[th.Tensor, ...]]:
        """Actions (squashed by ``tanh`` with ``squash_actions``) and the next states; see contrib's ``_predict``."""
        actions, states = super()._predict(observation, lstm_states, episode_starts, deterministic)
        return (th.tanh(actions) if self.squash_actions else actions), states

    @staticmethod
    def _process_sequence(  # type: ignore[override]  # contrib annotates the returned state pair as one Tensor
        features: th.Tensor,
        lstm_states: tuple[th.Tensor, th.Tensor],
        episode_starts: th.Tensor,
        lstm: nn.RNNBase,
    ) -> tuple[th.Tensor, tuple[th.Tensor, th.Tensor]]:
        """
        Run the GRU over a batch of sequences, resetting the hidden state where an episode starts.

        The batch holds ``n_seq`` sequences of equal (possibly padded) length, flattened sequence-major, as produced
        by contrib's buffers and by :class:`RecurrentSequenceRolloutBuffer`. Resets may fall anywhere inside a
        sequence. The GRU runs in one call per stretch of time steps in which no sequence resets, so a batch with
        resets only at its first step (a rollout step, or contrib's episode-split sequences) takes a single call.

        :param features: (n_seq * max_length, features_dim)
        :param lstm_states: ``(h, c)``, each (n_layers, n_seq, hidden_size); ``c`` is ignored
        :param episode_starts: (n_seq * max_length,), 1.0 where the step starts a new episode (state reset to zero
            before that step is processed)
        :param lstm: the GRU (named as in contrib)
        :return: GRU output (n_seq * max_length, hidden_size) and the final ``(h, zeros)``, each
            (n_layers, n_seq, hidden_size)
        """
        hidden = lstm_states[0]
        n_seq = hidden.shape[1]
        # (n_seq * max_length, features_dim) -> (n_seq, max_length, features_dim) -> (max_length, n_seq, features_dim)
        features_sequence = features.reshape((n_seq, -1, lstm.input_size)).swapaxes(0, 1)
        # (n_seq * max_length,) -> (n_seq, max_length) -> (max_length, n_seq)
        starts = episode_starts.reshape((n_seq, -1)).swapaxes(0, 1)
        max_length = starts.shape[0]
        # Time steps (after the first) at which at least one sequence resets; the GRU cannot reset mid-call.
        # A single step (rollout collection) needs no search, which would cost a device sync per env step.
        reset_steps = [] if max_length == 1 else (th.nonzero(starts[1:].any(dim=1)).flatten() + 1).tolist()
        bounds = [0, *reset_steps, max_length]
        outputs = []
        for begin, end in itertools.pairwise(bounds):
            # (n_seq,) -> (1, n_seq, 1), broadcast over layers and units
            hidden = (1.0 - starts[begin]).view(1, n_seq, 1) * hidden
            # nn.GRU's own result, through a loop whose second derivative is cheaper (see common/recurrent/gru.py)
            output, hidden = gru_sequence(lstm, features_sequence[begin:end], hidden)
            outputs.append(output)
        gru_output = outputs[0] if len(outputs) == 1 else th.cat(outputs)
        # (max_length, n_seq, hidden_size) -> (n_seq, max_length, hidden_size) -> (n_seq * max_length, hidden_size)
        gru_output = th.flatten(gru_output.transpose(0, 1), start_dim=0, end_dim=1)
        return gru_output, (hidden, th.zeros_like(hidden))
