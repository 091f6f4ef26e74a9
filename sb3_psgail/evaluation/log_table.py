"""What the evaluation records of a vehicle at a step, and the log's own values of it, computed once per frame.

:func:`~sb3_psgail.evaluation.rollout.evaluate` compares every controlled vehicle with the same vehicle in a replay of
the log (the ``logged_*`` columns). In a replay every vehicle's state at frame ``f`` is the log's at ``f``, with the
log's two previous frames as its history, whatever frame the instance started at; and its features and metrics only
see the vehicles of its recording that are present at ``f``. So the logged values are a function of (recording,
vehicle, frame) alone. :class:`LogTable` computes them once per frame, by the same simulator step and the same metric
code as a replay (an instance started one frame earlier and stepped once), and every evaluation on that simulator
gathers its ``logged_*`` columns from the table instead of replaying the log beside each batch. The values
are the same to the bit: ``tests/evaluation/test_log_table.py`` compares the two paths.
"""

from __future__ import annotations

import weakref
from typing import Any

import numpy as np

from sb3_psgail.sim.metric_registry import MetricNamesView, column_metric_names, metric_entries
from sb3_psgail.sim.step_metrics import VehicleObservation, compute_step_metrics, observe_vehicles
from sb3_psgail.sim.simulator import InstanceSpec, Simulator, SimState

#: Per-step metrics recorded for the simulated and the logged vehicles (DataFrame columns): the step metrics of the
#: registry registered with ``column=True``, in registration order (a read-only, always current view).
ROLLOUT_METRICS: MetricNamesView = MetricNamesView(column_metric_names)
#: Pose columns recorded besides the metrics.
POSE_COLUMNS: tuple[str, ...] = ("x", "y", "heading")


def record_vehicles(sim: Simulator, state: SimState, obs: VehicleObservation) -> dict[str, np.ndarray]:
    """Pose and metric values of the observed vehicles; undefined float values become NaN.

    :param sim: the simulator of ``state``
    :param state: the state after a step
    :param obs: the observed vehicles and their features
    :return: column name (:data:`POSE_COLUMNS`, then :data:`ROLLOUT_METRICS`) -> (n,) values
    """
    out = {name: np.asarray(getattr(state, name)[obs.vehicles], dtype=np.float64) for name in POSE_COLUMNS}
    for name, res in compute_step_metrics(sim, state, obs, column_metric_names()).items():
        value = np.asarray(res.value)
        if not res.valid.all():
            if value.dtype == np.bool_:
                raise RuntimeError(f"metric {name} is undefined for a vehicle with a full history")
            value = np.where(res.valid, value, np.nan)
        out[name] = value
    return out


class LogTable:
    """Pose and :data:`ROLLOUT_METRICS` of every logged vehicle at every frame of its recordings, filled on demand.

    Entries follow the simulator's flat log bank (vehicle ``v`` of recording ``s`` at frame ``f`` is entry
    ``sim.scene_offset[s] + v * num_frames + f``). A frame is computed the first time an evaluation needs it, for every
    vehicle present there with two logged frames of history (what a controlled vehicle always has).

    :param sim: the simulator whose recordings are tabulated
    :param max_instances: most frames computed side by side in one simulator state (bounds memory)
    """

    def __init__(self, sim: Simulator, max_instances: int = 256) -> None:
        if max_instances < 1:
            raise ValueError(f"max_instances must be >= 1, got {max_instances}")
        self.sim = sim
        self.max_instances = max_instances
        #: the simulator settings the values were computed with (the table is rebuilt if they change)
        self.settings = _settings(sim)
        self.num_frames = np.array([s.num_frames for s in sim.scenes], dtype=np.int64)
        #: index of each recording's first frame in :attr:`frame_done`
        self.frame_offset = np.concatenate([[0], np.cumsum(self.num_frames)[:-1]]).astype(np.int64)
        self.frame_done = np.zeros(int(self.num_frames.sum()), dtype=bool)
        #: (bank size,) True where the entry holds a computed value
        self.known = np.zeros(len(sim.bank_x), dtype=bool)
        self.values: dict[str, np.ndarray] = {}

    def gather(self, scene: np.ndarray, vehicle: np.ndarray, frame: np.ndarray) -> dict[str, np.ndarray]:
        """The logged values of vehicles at frames, computing the frames not yet in the table.

        :param scene: (...) recording index of each entry
        :param vehicle: (...) vehicle index within its recording
        :param frame: (...) frame (column index of the recording)
        :return: column name -> values of the shape of ``frame``
        :raises ValueError: for a vehicle that is not present with two frames of history at its frame
        """
        scene, vehicle, frame = np.broadcast_arrays(*(np.asarray(a, dtype=np.int64) for a in (scene, vehicle, frame)))
        self._fill(scene.ravel(), frame.ravel())
        idx = self.sim.scene_offset[scene] + vehicle * self.num_frames[scene] + frame
        missing = ~self.known[idx]
        if missing.any():
            k = np.flatnonzero(missing.ravel())[0]
            s, v, f = int(scene.ravel()[k]), int(vehicle.ravel()[k]), int(frame.ravel()[k])
            raise ValueError(
                f"vehicle index {v} of scene {self.sim.scenes[s].scene_id!r} is not present with two logged frames of "
                f"history at frame {f}, so it has no logged values there"
            )
        return {name: values[idx] for name, values in self.values.items()}

    def _fill(self, scene: np.ndarray, frame: np.ndarray) -> None:
        """Compute every frame of ``(scene, frame)`` (flat, repeats allowed) that is not in the table yet."""
        key = self.frame_offset[scene] + frame
        bad = (frame < 3) | (frame >= self.num_frames[scene])
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(
                f"frame {int(frame[k])} of scene {self.sim.scenes[int(scene[k])].scene_id!r} has no logged values: a "
                f"replayed frame needs two frames of history and a step, so frames 3..{int(self.num_frames[scene[k]]) - 1}"
            )
        new = ~self.frame_done[key]
        todo, first = np.unique(key[new], return_index=True)
        if len(todo) == 0:
            return
        scenes, frames = scene[new][first], frame[new][first]
        empty = np.zeros(0, dtype=np.int64)
        zero = np.zeros(0)
        for lo in range(0, len(todo), self.max_instances):  # a few chunks of frames, all stepped side by side
            # an instance started one frame earlier and stepped once: the state a replay has at that frame
            specs = [
                InstanceSpec(scene=int(s), start=int(f) - 1, controlled=empty, horizon=1)
                for s, f in zip(scenes[lo : lo + self.max_instances], frames[lo : lo + self.max_instances], strict=True)
            ]
            state, _ = self.sim.reset(specs)
            state, _ = self.sim.step(state, zero, zero)
            rows = np.flatnonzero(state.present & state.prev_valid.all(axis=1))
            record = record_vehicles(self.sim, state, observe_vehicles(self.sim, state, rows))
            idx = state.log_row[rows] + state.frame[rows]
            for name, value in record.items():
                if name not in self.values:
                    self.values[name] = np.zeros(len(self.known), dtype=value.dtype)
                elif self.values[name].dtype != value.dtype:
                    raise RuntimeError(f"column {name} changed dtype from {self.values[name].dtype} to {value.dtype}")
                self.values[name][idx] = value
            self.known[idx] = True
        self.frame_done[todo] = True


def _settings(sim: Simulator) -> tuple[Any, ...]:
    # the registered column metrics too: registering or replacing one must not serve stale columns
    columns = tuple(e for e in metric_entries("step") if e.column)
    return (sim.dynamics_config, sim.observation_config, sim.metrics_config, columns)


_TABLES: weakref.WeakKeyDictionary[Simulator, LogTable] = weakref.WeakKeyDictionary()


def log_table(sim: Simulator) -> LogTable:
    """The simulator's :class:`LogTable`, kept while the simulator lives (rebuilt if its settings changed)."""
    table = _TABLES.get(sim)
    if table is None or table.settings != _settings(sim):
        table = LogTable(sim)
        _TABLES[sim] = table
    return table
