"""Training checkpoints that a run resumes from exactly: the model zip plus everything the next iteration draws on.

A checkpoint is a folder ``iter_<n>/`` holding

- ``model.zip``: the model as :meth:`AdversarialTrainer.save` writes it (policy, value and discriminator networks with their
  optimizers, the reward normaliser, the curriculum position, ``num_timesteps``, ``n_iterations``);
- ``training_state.pkl``: what the zip leaves out and the next iteration needs: the discriminator's replay memory and its
  sampling position and generator, the reward wrapper's pending observation and episode returns, the env's sampler
  RNG and simulator state, the last observation and recurrent states of every slot, and torch's, numpy's and
  Python's global RNG states;
- ``config.json`` (optional): the configuration of the run that wrote it.

The folder is written under a temporary name and renamed into place, so a checkpoint is either complete or absent.
Resuming from one, :func:`load_checkpoint` followed by ``learn(remaining, reset_num_timesteps=False)``, gives the
same parameters, bit for bit on CPU, as the run that was never stopped, when the env is the in-process
:class:`~sb3_psgail.envs.DrivingVecEnv`. Multi-process and Ray envs do not export their workers' state: their resume
restarts the env's sampling (new episodes from a reset, with a warning), so it is not bit-identical.

The state file is a pickle, like SB3's zips: load checkpoints only from sources you trust.
"""

from __future__ import annotations

import copy
import io
import json
import os
import pickle
import random
import re
import shutil
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper, VecMonitor

from sb3_psgail.adversarial.gail import GAIL
from sb3_psgail.adversarial.psgail import PSGAIL
from sb3_psgail.adversarial.rail import RAIL
from sb3_psgail.adversarial.inputs import unwrap_driving_env
from sb3_psgail.common.files import partial_path, remove_stale_partials
from sb3_psgail.common.model_zip import read_model_data, saved_class_name
from sb3_psgail.trpo_recurrent import RecurrentTRPO

MODEL_FILE = "model.zip"
STATE_FILE = "training_state.pkl"
CONFIG_FILE = "config.json"
#: version of the state file's layout
STATE_FORMAT = 1
_CHECKPOINT_NAME = re.compile(r"^iter_(\d+)$")


#: the package's model classes by name, as their zips record it
MODEL_CLASSES: dict[str, type] = {c.__name__: c for c in (RecurrentTRPO, GAIL, PSGAIL, RAIL)}


def load_model(
    path: str | os.PathLike | io.BufferedIOBase,
    env: VecEnv | None = None,
    device: th.device | str = "auto",
    **kwargs: Any,
) -> Any:
    """Load a model of any of the package's classes by the class its zip records (:data:`MODEL_CLASSES`).

    :param path: the model zip, or a binary file object
    :param env: the env to run it on (None: prediction only)
    :param device: torch device
    :param kwargs: more keyword arguments of the class's ``load`` (``demonstrations=`` for the adversarial ones)
    :return: the model, of the class that saved it
    :raises FileNotFoundError: there is no such file
    :raises ValueError: not a readable model zip, or a class that is not the package's
    """
    data, names = read_model_data(path)
    saved = saved_class_name(data, names)
    if saved not in MODEL_CLASSES:
        where = getattr(path, "name", "the file object") if hasattr(path, "read") else os.fspath(path)  # type: ignore[arg-type]
        raise ValueError(
            f"{where}: a model of class {saved!r}, not one of sb3-psgail's ({', '.join(MODEL_CLASSES)}); load it with "
            "its own class"
        )
    cls: Any = MODEL_CLASSES[saved]
    return cls.load(path, env, device, **kwargs)


def copy_weights(source: Any, model: Any) -> None:
    """Copy the policy and discriminator weights (with their input normalisation) of one adversarial model into another.

    A warm start: the target keeps its own optimizers, iteration count and curriculum position, so training it starts
    afresh from the copied weights.

    :param source: a loaded GAIL / PSGAIL / RAIL model
    :param model: the model to initialise (of the same network settings)
    :raises ValueError: the source has no discriminator, or a network of other shapes
    """
    for name in ("policy", "discriminator"):
        theirs = getattr(source, name, None)
        if theirs is None:
            raise ValueError(f"a {type(source).__name__} has no {name} to start from")
        try:
            getattr(model, name).load_state_dict(theirs.state_dict())
        except RuntimeError as exc:  # torch: missing keys or other shapes
            first = str(exc).strip().splitlines()
            raise ValueError(
                f"its {name} does not fit this model's ({first[0] if first else exc}); start from a model of the same "
                "algorithm and network settings"
            ) from exc


def checkpoint_name(n_iterations: int) -> str:
    """Folder name of the checkpoint taken after ``n_iterations`` policy iterations."""
    return f"iter_{n_iterations:06d}"


def find_checkpoints(folder: str | os.PathLike) -> list[Path]:
    """Complete checkpoints in ``folder``, oldest (fewest iterations) first; half-written ones are ignored.

    :param folder: a folder of checkpoints (``OUTPUT/checkpoints``)
    """
    root = Path(folder)
    if not root.is_dir():
        return []
    found = []
    for p in root.iterdir():
        m = _CHECKPOINT_NAME.match(p.name)
        if m and p.is_dir() and (p / MODEL_FILE).is_file() and (p / STATE_FILE).is_file():
            found.append((int(m.group(1)), p))
    return [p for _, p in sorted(found)]


def _monitor(env: VecEnv) -> VecMonitor | None:
    inner: Any = env
    while isinstance(inner, VecEnvWrapper):
        if isinstance(inner, VecMonitor):
            return inner
        inner = inner.venv
    return None


def _map_states(states: Any, fn: Callable[[th.Tensor], th.Tensor]) -> Any:
    """Apply ``fn`` to every tensor of an ``RNNStates`` (a NamedTuple of tuples of tensors)."""
    return type(states)(*(tuple(fn(t) for t in part) for part in states))


def get_training_state(model: Any) -> dict[str, Any]:
    """What the model zip leaves out and the next iteration of ``model`` needs (see the module docstring).

    Take it between iterations (before a rollout, or after ``learn`` returns): mid-rollout the rollout buffer would
    be missing.

    :param model: a :class:`~sb3_psgail.adversarial.trainer.AdversarialTrainer` with its env and demonstrations
    :return: a picklable dict for :func:`set_training_state`
    """
    if model.env is None or model.discriminator_trainer is None:
        raise ValueError("a training state needs the model's env and demonstrations")
    driving = unwrap_driving_env(model.env)
    monitor = _monitor(model.env)
    lstm = model._last_lstm_states
    return {
        "format": STATE_FORMAT,
        "class": type(model).__name__,
        "n_iterations": model.n_iterations,
        "num_timesteps": model.num_timesteps,
        "episode_num": model._episode_num,
        "ep_info_buffer": copy.deepcopy(model.ep_info_buffer),
        "ep_success_buffer": copy.deepcopy(model.ep_success_buffer),
        "last_obs": copy.deepcopy(model._last_obs),
        "last_original_obs": copy.deepcopy(model._last_original_obs),
        "last_episode_starts": copy.deepcopy(model._last_episode_starts),
        # (n_layers, n_envs, hidden) tensors of the actor's and the value net's recurrent states
        "last_lstm_states": None if lstm is None else _map_states(lstm, lambda t: t.detach().cpu().clone()),
        "torch_rng": th.get_rng_state(),
        "cuda_rng": th.cuda.get_rng_state_all() if th.cuda.is_available() else None,
        "numpy_rng": np.random.get_state(),
        "python_rng": random.getstate(),
        "train_generator": model._train_generator.get_state(),
        "discriminator_trainer": model.discriminator_trainer.training_state(),
        "reward_wrapper": model.reward_wrapper.training_state(),
        "monitor": None
        if monitor is None
        else copy.deepcopy(
            {"returns": monitor.episode_returns, "lengths": monitor.episode_lengths, "count": monitor.episode_count}
        ),
        # the multi-process and Ray envs have no get_state: their workers' state stays where it is
        "env": driving.get_state() if hasattr(driving, "get_state") else None,
    }


def set_training_state(model: Any, state: dict[str, Any]) -> None:
    """Put back what :func:`get_training_state` took, into a model loaded from the same checkpoint's zip.

    :param model: the loaded model, with its env (built as in the run that saved) and demonstrations
    :param state: the training state
    """
    if state.get("format") != STATE_FORMAT:
        raise ValueError(f"training state format {state.get('format')!r} is not {STATE_FORMAT} (written by another version)")
    if state["class"] != type(model).__name__:
        raise ValueError(f"the training state is of a {state['class']} run, the model is a {type(model).__name__}")
    if model.env is None or model.discriminator_trainer is None:
        raise ValueError("restoring a training state needs the model's env and demonstrations")
    state = copy.deepcopy(state)
    model.n_iterations = int(state["n_iterations"])
    model.num_timesteps = int(state["num_timesteps"])
    model._episode_num = state["episode_num"]
    model.ep_info_buffer = state["ep_info_buffer"]
    model.ep_success_buffer = state["ep_success_buffer"]
    model.discriminator_trainer.set_training_state(state["discriminator_trainer"])
    model.reward_wrapper.set_training_state(state["reward_wrapper"])
    driving = unwrap_driving_env(model.env)
    if state["env"] is not None and hasattr(driving, "set_state"):
        driving.set_state(state["env"])
        model._last_obs = state["last_obs"]
        model._last_original_obs = state["last_original_obs"]
        model._last_episode_starts = state["last_episode_starts"]
        if state["last_lstm_states"] is not None:
            model._last_lstm_states = _map_states(state["last_lstm_states"], lambda t: t.to(model.device))
        monitor = _monitor(model.env)
        if monitor is not None and state["monitor"] is not None:
            monitor.episode_returns = state["monitor"]["returns"]
            monitor.episode_lengths = state["monitor"]["lengths"]
            monitor.episode_count = state["monitor"]["count"]
    else:
        # The env cannot be put back where it was: the next learn() resets it, and every slot starts a new episode.
        warnings.warn(
            f"the env state was not restored ({type(driving).__name__} does not export it): the resumed run starts new "
            "episodes from a reset, so it is not bit-identical to an uninterrupted run",
            stacklevel=2,
        )
        model._last_obs = None
    th.set_rng_state(state["torch_rng"])
    if state["cuda_rng"] is not None and th.cuda.is_available() and len(state["cuda_rng"]) == th.cuda.device_count():
        th.cuda.set_rng_state_all(state["cuda_rng"])
    np.random.set_state(state["numpy_rng"])
    random.setstate(state["python_rng"])
    if state.get("train_generator") is not None:  # absent from the checkpoints of earlier versions
        model._train_generator.set_state(state["train_generator"])


def write_folder_atomically(target: Path, write: Callable[[Path], None]) -> Path:
    """Write a folder under a temporary name and rename it to ``target`` (replacing an older one), so that readers
    see either the old folder or the complete new one.

    :param target: the folder to create
    :param write: fills the temporary folder it is given
    :return: ``target``
    """
    target.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_partials(target)  # left by a save that was killed
    # names of this process and call: a second process saving the same target never writes into these
    tmp, old = partial_path(target), partial_path(target, ".old")
    tmp.mkdir()
    try:
        write(tmp)
        if target.exists():
            os.replace(target, old)
            os.replace(tmp, target)
            shutil.rmtree(old)
        else:
            os.replace(tmp, target)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return target


def save_checkpoint(
    model: Any, folder: str | os.PathLike, config: dict[str, Any] | None = None, state: dict[str, Any] | None = None
) -> Path:
    """Write a checkpoint folder (model zip, training state, config) atomically.

    :param model: the model, between iterations
    :param folder: the checkpoint folder to write (e.g. ``OUTPUT/checkpoints/iter_000010``)
    :param config: the run's configuration, written as ``config.json`` beside the model it describes
    :param state: a training state taken earlier (default: taken now)
    :return: the folder
    """
    state = get_training_state(model) if state is None else state

    def write(tmp: Path) -> None:
        model.save(tmp / MODEL_FILE)
        with open(tmp / STATE_FILE, "wb") as f:
            pickle.dump(state, f, protocol=pickle.HIGHEST_PROTOCOL)
        if config is not None:
            (tmp / CONFIG_FILE).write_text(json.dumps(config, indent=2, sort_keys=True))

    return write_folder_atomically(Path(folder), write)


def load_checkpoint(
    folder: str | os.PathLike, env: VecEnv, demonstrations: Any, cls: type | None = None, device: th.device | str = "auto"
) -> Any:
    """Load a checkpoint so that ``learn(remaining, reset_num_timesteps=False)`` continues the run exactly.

    :param folder: a checkpoint folder written by :func:`save_checkpoint`
    :param env: the training env, built as in the run that saved (same recordings, slots and seed)
    :param demonstrations: the same expert data as in that run
    :param cls: the model class (default: the one named in the training state: GAIL, PSGAIL or RAIL)
    :param device: torch device
    :return: the model, ready to go on learning
    """
    path = Path(folder)
    for name in (MODEL_FILE, STATE_FILE):
        if not (path / name).is_file():
            raise FileNotFoundError(f"{path} is not a complete checkpoint: {name} is missing")
    with open(path / STATE_FILE, "rb") as f:
        try:
            state = pickle.load(f)
        except Exception as exc:
            raise ValueError(f"{path / STATE_FILE} cannot be read ({type(exc).__name__}: {exc})") from exc
    if cls is None:
        if state.get("class") not in MODEL_CLASSES or state.get("class") == "RecurrentTRPO":
            raise ValueError(f"{path / STATE_FILE}: unknown model class {state.get('class')!r}")
        cls = MODEL_CLASSES[state["class"]]
    model = cls.load(path / MODEL_FILE, env=env, demonstrations=demonstrations, device=device)  # type: ignore[attr-defined]
    set_training_state(model, state)
    return model


class TrainingCheckpointCallback(BaseCallback):
    """Save a checkpoint every ``save_freq`` policy iterations, and stop training cleanly when asked to.

    Like SB3's ``CheckpointCallback``, but counted in policy iterations and writing whole checkpoint folders (see the
    module docstring). At the start of every rollout it also keeps the training state in memory: after
    :meth:`request_stop` (from a signal handler) the current rollout stops at its next step, and
    :meth:`restore_last_boundary` puts the model back at that start, so the checkpoint written then is exact.

    :param save_path: folder of the checkpoints (``OUTPUT/checkpoints``)
    :param save_freq: iterations between checkpoints (0: only when asked, through :meth:`request_stop`)
    :param keep: checkpoints kept; older ones are deleted (None: keep all)
    :param config: the run's configuration, written into each checkpoint
    :param verbose: 1 prints a line per checkpoint
    """

    def __init__(
        self,
        save_path: str | os.PathLike,
        save_freq: int,
        keep: int | None = 2,
        config: dict[str, Any] | None = None,
        verbose: int = 0,
    ) -> None:
        super().__init__(verbose)
        if save_freq < 0:
            raise ValueError(f"save_freq must be >= 0, got {save_freq}")
        if keep is not None and keep < 1:
            raise ValueError(f"keep must be >= 1 or None, got {keep}")
        self.save_path = Path(save_path)
        self.save_freq = save_freq
        self.keep = keep
        self.config = config
        self.stop_requested = False
        self._boundary: dict[str, Any] | None = None
        self._last_saved: int | None = None
        #: the folder the last :meth:`save` wrote (None before the first)
        self.last_path: Path | None = None

    def _iteration(self) -> int:
        return int(getattr(self.model, "n_iterations", 0))

    @property
    def last_saved(self) -> int | None:
        """The iteration of the last checkpoint written (None before the first)."""
        return self._last_saved

    def request_stop(self) -> None:
        """Stop the training at the next env step (safe to call from a signal handler)."""
        self.stop_requested = True

    def _on_rollout_start(self) -> None:
        # Between iterations: the state the next iteration starts from, exactly as a checkpoint would hold it.
        self._boundary = get_training_state(self.model)
        n = self._iteration()
        if self.save_freq > 0 and n > 0 and n % self.save_freq == 0 and n != self._last_saved:
            self.save(self._boundary)

    def _on_step(self) -> bool:
        return not self.stop_requested

    def _on_training_end(self) -> None:
        # learn() ended after a whole iteration (unless stopped mid-rollout): that is a boundary too
        n = self._iteration()
        if not self.stop_requested and self.save_freq > 0 and n > 0 and n % self.save_freq == 0 and n != self._last_saved:
            self.save()

    def restore_last_boundary(self) -> bool:
        """After a stopped rollout, put the model back at that rollout's start (the env included).

        :return: False when the model is already between iterations (no rollout started, or the last one was
            trained on before learn() ended)
        """
        b = self._boundary
        if b is None or b["n_iterations"] != self._iteration() or b["num_timesteps"] == self.model.num_timesteps:
            return False
        set_training_state(self.model, b)
        return True

    def save(self, state: dict[str, Any] | None = None) -> Path:
        """Write the checkpoint of the model's current iteration and delete the oldest beyond ``keep``.

        :param state: the training state to write (default: taken now)
        :return: the checkpoint folder
        """
        n = self._iteration()
        path = save_checkpoint(self.model, self.save_path / checkpoint_name(n), self.config, state)
        self._last_saved = n
        self.last_path = path
        if self.keep is not None:
            for old in find_checkpoints(self.save_path)[: -self.keep]:
                shutil.rmtree(old)
        if self.verbose >= 1:
            print(f"checkpoint: {path}")
        return path


__all__ = [
    "MODEL_CLASSES",
    "TrainingCheckpointCallback",
    "find_checkpoints",
    "get_training_state",
    "load_checkpoint",
    "load_model",
    "save_checkpoint",
    "set_training_state",
    "write_folder_atomically",
]
