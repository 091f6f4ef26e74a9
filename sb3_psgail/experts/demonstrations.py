"""Expert demonstrations: the observation features (``NUM_FEATURES``) and the logged actions of every recorded vehicle.

The features come from the very extractor the environment uses (:func:`sb3_psgail.sim.features.compute_features`), on
the replayed log, so expert and policy observations are computed the same way. All frames of a recording are
extracted in one vectorised call per chunk of frames (each frame is one group of vehicles).
"""

from __future__ import annotations

import logging
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, overload

import numpy as np

from sb3_psgail.extras import require
from sb3_psgail.datatypes.scene import Scene
from sb3_psgail.sim import dynamics
from sb3_psgail.sim.config import DynamicsConfig, ObservationConfig
from sb3_psgail.sim.features import NUM_FEATURES, VehicleSnapshot, compute_features
from sb3_psgail.datatypes.roadway import Frenet
from sb3_psgail.sim.simulator import Simulator

logger = logging.getLogger(__name__)

#: Frames of history the temporal features need (jerk and angular rates use two backward differences).
HISTORY_FRAMES = 2


@dataclass(frozen=True)
class Demonstration:
    """One logged vehicle's observation-action pairs.

    :param scene_id: the recording
    :param vehicle_id: the vehicle's id in the recording
    :param frames: (T,) int64 frame indices (columns of the scene's arrays) of the pairs
    :param observations: (T, NUM_FEATURES) float32 features at each frame
    :param actions: (T, 2) float32 normalised (accel, turn rate) taking frame t to t + 1, in [-1, 1]
    """

    scene_id: str
    vehicle_id: int
    frames: np.ndarray
    observations: np.ndarray
    actions: np.ndarray

    def __post_init__(self) -> None:
        t = len(self.frames)
        if self.observations.shape != (t, NUM_FEATURES) or self.actions.shape != (t, 2):
            raise ValueError(
                f"demonstration {self.scene_id}/{self.vehicle_id}: observations {self.observations.shape} and actions "
                f"{self.actions.shape} must be ({t}, {NUM_FEATURES}) and ({t}, 2)"
            )

    def __len__(self) -> int:
        return len(self.frames)


@dataclass
class ExtractionReport:
    """What :func:`extract_demonstrations` kept and skipped.

    :param num_vehicles: logged vehicles seen
    :param num_kept: vehicles that became demonstrations
    :param skipped_short: vehicles skipped because they had fewer than ``min_length`` usable frames, per scene
    :param num_pairs: observation-action pairs kept
    :param num_clipped: actions outside the bounds, clipped to [-1, 1] (counted per component)
    :param num_clipped_accel: of those, acceleration components
    :param num_clipped_turn: of those, turn-rate components
    :param num_pairs_clipped: pairs with at least one clipped component
    :param clipped_per_scene: clipped components per scene id (scenes with none are left out)
    """

    num_vehicles: int = 0
    num_kept: int = 0
    skipped_short: dict[str, int] = field(default_factory=dict)
    num_pairs: int = 0
    num_clipped: int = 0
    num_clipped_accel: int = 0
    num_clipped_turn: int = 0
    num_pairs_clipped: int = 0
    clipped_per_scene: dict[str, int] = field(default_factory=dict)

    def as_dict(self) -> dict[str, Any]:
        return {
            "num_vehicles": self.num_vehicles,
            "num_kept": self.num_kept,
            "skipped_short": dict(self.skipped_short),
            "num_pairs": self.num_pairs,
            "num_clipped": self.num_clipped,
            "num_clipped_accel": self.num_clipped_accel,
            "num_clipped_turn": self.num_clipped_turn,
            "num_pairs_clipped": self.num_pairs_clipped,
            "clipped_per_scene": dict(self.clipped_per_scene),
        }


@overload
def extract_demonstrations(
    scenes: Sequence[Scene],
    min_length: int = ...,
    dynamics_config: DynamicsConfig | None = ...,
    observation_config: ObservationConfig | None = ...,
    max_chunk: int = ...,
    simulator: Simulator | None = ...,
    return_report: Literal[False] = ...,
) -> list[Demonstration]: ...


@overload
def extract_demonstrations(
    scenes: Sequence[Scene],
    min_length: int = ...,
    dynamics_config: DynamicsConfig | None = ...,
    observation_config: ObservationConfig | None = ...,
    max_chunk: int = ...,
    simulator: Simulator | None = ...,
    *,
    return_report: Literal[True],
) -> tuple[list[Demonstration], ExtractionReport]: ...


def extract_demonstrations(
    scenes: Sequence[Scene],
    min_length: int = 10,
    dynamics_config: DynamicsConfig | None = None,
    observation_config: ObservationConfig | None = None,
    max_chunk: int = 20_000,
    simulator: Simulator | None = None,
    return_report: bool = False,
) -> list[Demonstration] | tuple[list[Demonstration], ExtractionReport]:
    """Features and expert actions of every logged vehicle of the scenes.

    A frame is usable when the vehicle is present at the two frames before it (so the temporal features are defined)
    and at the frame after it (so the action is). Vehicles with fewer than ``min_length`` usable frames are skipped,
    counted and reported (a warning); they stay in the scenes as obstacles.

    :param scenes: the recordings
    :param min_length: fewest usable frames a vehicle needs to become a demonstration
    :param dynamics_config: action bounds used to normalise the actions (default [-4, 4] m/s², [-0.15, 0.15] rad/s)
    :param observation_config: feature settings (must match the environment's)
    :param max_chunk: most ego vehicle-frames per vectorised call (bounds memory)
    :param simulator: an existing simulator over the same scenes, to reuse its projected log
    :param return_report: also return an :class:`ExtractionReport`
    :return: the demonstrations (and the report)
    """
    if min_length < 1:
        raise ValueError(f"min_length must be >= 1, got {min_length}")
    sim = simulator if simulator is not None else Simulator(scenes, dynamics_config, observation_config)
    if len(sim.scenes) != len(scenes) or any(a is not b for a, b in zip(sim.scenes, scenes, strict=False)):
        raise ValueError("simulator must have been built on the same scenes")
    cfg = sim.dynamics_config
    report = ExtractionReport()
    demos: list[Demonstration] = []
    for s, scene in enumerate(scenes):  # once per recording
        demos.extend(_extract_scene(sim, s, scene, min_length, cfg, max_chunk, report))
    skipped = sum(report.skipped_short.values())
    if skipped:
        # one short line (a per-scene list runs to hundreds of characters on real data); the detail is in the
        # report and at debug level
        scenes_hit = sum(1 for v in report.skipped_short.values() if v)
        warnings.warn(
            f"extract_demonstrations skipped {skipped} of {report.num_vehicles} vehicles with fewer than {min_length} "
            f"usable frames, in {scenes_hit} of {len(scenes)} scenes (they stay as obstacles)",
            stacklevel=2,
        )
        logger.debug("vehicles skipped per scene: %s", report.skipped_short)
    if report.num_clipped:
        # other code relies on |actions| <= 1, so they stay clipped; but an expert action beyond the bounds is a sign
        # of implausible motion in the recording (or of bounds too tight for it), so say how many (one line: the
        # per-scene counts are in the report and at debug level)
        warnings.warn(
            f"extract_demonstrations clipped {report.num_clipped} expert action component(s) to [-1, 1] "
            f"(acceleration: {report.num_clipped_accel}, turn rate: {report.num_clipped_turn}; in "
            f"{report.num_pairs_clipped} of {report.num_pairs} pairs): the logged motion exceeds the action bounds "
            f"{cfg.accel_bounds} m/s² and {cfg.turn_rate_bounds} rad/s",
            stacklevel=2,
        )
        logger.debug("expert action components clipped per scene: %s", report.clipped_per_scene)
    return (demos, report) if return_report else demos


def _extract_scene(
    sim: Simulator, s: int, scene: Scene, min_length: int, cfg: DynamicsConfig, max_chunk: int, report: ExtractionReport
) -> list[Demonstration]:
    n, nf = scene.num_vehicles, scene.num_frames
    pres = scene.present
    usable = np.zeros_like(pres)
    usable[:, HISTORY_FRAMES:-1] = pres[:, HISTORY_FRAMES:-1] & pres[:, 1:-2] & pres[:, :-3] & pres[:, HISTORY_FRAMES + 1 :]
    counts = usable.sum(axis=1)
    keep = counts >= min_length
    report.num_vehicles += n
    report.skipped_short[scene.scene_id] = report.skipped_short.get(scene.scene_id, 0) + int((~keep).sum())
    usable &= keep[:, None]
    # actions of the smoothed log: entry f takes frame f to f + 1
    accel, turn = dynamics.inverse(np.nan_to_num(scene.heading), np.nan_to_num(scene.speed), scene.dt)
    act = dynamics.normalize_action(accel, turn, cfg)  # (n, nf - 1, 2)
    # every present (vehicle, frame) is visible to the others; egos are the usable ones
    base = sim.scene_offset[s]
    vv, ff = np.nonzero(pres)
    order = np.lexsort((vv, ff))  # frame-major, so chunks are runs of whole frames
    vv, ff = vv[order], ff[order]
    idx = base + vv * nf + ff
    # the pairs in vehicle-major order (a run of frames per kept vehicle): each chunk's features go to their rows
    uv, uf = np.nonzero(usable)
    row_of = np.full((n, nf), -1, dtype=np.int64)
    row_of[uv, uf] = np.arange(len(uv))
    obs = np.empty((len(uv), NUM_FEATURES), dtype=np.float32)
    frame_starts = np.searchsorted(ff, np.arange(nf + 1)).tolist()  # Python ints: the chunking loop runs per frame
    f0 = 0
    while f0 < nf:  # chunks of whole frames, at most max_chunk vehicle-frames each
        f1 = f0 + 1
        while f1 < nf and frame_starts[f1 + 1] - frame_starts[f0] <= max_chunk:
            f1 += 1
        sl = slice(frame_starts[f0], frame_starts[f1])
        cv, cf, ci = vv[sl], ff[sl], idx[sl]
        ego = np.flatnonzero(usable[cv, cf])
        if len(ego):
            prev1, prev2 = ci - 1, ci - 2
            ok1 = (cf >= 1) & sim.bank_present[np.maximum(prev1, 0)]
            ok2 = (cf >= 2) & sim.bank_present[np.maximum(prev2, 0)]
            snap = VehicleSnapshot(
                x=sim.bank_x[ci],
                y=sim.bank_y[ci],
                heading=sim.bank_heading[ci],
                speed=sim.bank_speed[ci],
                length=scene.length[cv].astype(np.float64),
                width=scene.width[cv].astype(np.float64),
                present=np.ones(len(ci), dtype=bool),
                group=cf - f0,
                prev_speed=np.stack([sim.bank_speed[prev1], sim.bank_speed[prev2]], axis=1),
                prev_heading=np.stack([sim.bank_heading[prev1], sim.bank_heading[prev2]], axis=1),
                prev_phi=np.stack([sim.bank_phi[prev1], sim.bank_phi[prev2]], axis=1),
                prev_valid=np.stack([ok1, ok2], axis=1),
            )
            frenet = Frenet(*(a[ci] for a in sim.bank_frenet))
            obs[row_of[cv[ego], cf[ego]]] = compute_features(snap, frenet, ego, scene.dt, sim.observation_config)
        f0 = f1
    acts = act[uv, uf]  # (num_pairs, 2)
    out = np.abs(acts) > 1  # components beyond the bounds
    if out.any():
        report.num_clipped += int(out.sum())
        report.num_clipped_accel += int(out[:, 0].sum())
        report.num_clipped_turn += int(out[:, 1].sum())
        report.num_pairs_clipped += int(out.any(axis=1).sum())
        report.clipped_per_scene[scene.scene_id] = report.clipped_per_scene.get(scene.scene_id, 0) + int(out.sum())
    acts = np.clip(acts, -1.0, 1.0).astype(np.float32)
    ends = np.cumsum(counts * keep)
    demos = []
    for v in np.flatnonzero(keep):  # assembling per-vehicle records; the features above were one call per chunk
        lo, hi = ends[v] - counts[v], ends[v]
        demos.append(
            Demonstration(
                scene_id=scene.scene_id,
                vehicle_id=int(scene.vehicle_ids[v]),
                frames=uf[lo:hi].astype(np.int64),
                observations=obs[lo:hi].copy(),
                actions=acts[lo:hi].copy(),
            )
        )
    report.num_kept += len(demos)
    report.num_pairs += sum(len(d) for d in demos)
    return demos


def stack_demonstrations(demos: Sequence[Demonstration]) -> tuple[np.ndarray, np.ndarray]:
    """All pairs of the demonstrations stacked.

    :return: ``(observations (N, NUM_FEATURES), actions (N, 2))`` float32
    """
    if len(demos) == 0:
        raise ValueError("no demonstrations to stack")
    return np.concatenate([d.observations for d in demos]), np.concatenate([d.actions for d in demos])


def to_imitation_trajectories(demos: Sequence[Demonstration]) -> list[Any]:
    """Convert to ``imitation.data.types.Trajectory`` objects (needs the ``imitation`` extra).

    imitation wants one more observation than actions, so each trajectory keeps all observations and drops the last
    action; ``terminal`` is True (the vehicle's recording ends there).

    :return: one Trajectory per demonstration with at least two pairs
    """
    require("imitation", "to_imitation_trajectories")
    from imitation.data.types import Trajectory

    return [Trajectory(obs=d.observations, acts=d.actions[:-1], infos=None, terminal=True) for d in demos if len(d) >= 2]


def keep_controllable(
    demos: Sequence[Demonstration], scenes: Sequence[Scene], controllable: Sequence[np.ndarray | None]
) -> list[Demonstration]:
    """The demonstrations of the vehicles that may be controlled, so that the experts are the vehicles the policy drives.

    :param demos: demonstrations of the scenes (:func:`extract_demonstrations`)
    :param scenes: the scenes
    :param controllable: per scene, a (num_vehicles,) bool mask of the vehicles that may be controlled, or None for all
        (the ``controllable`` argument of :class:`~sb3_psgail.envs.DrivingVecEnv`)
    :return: the demonstrations kept, in their order
    """
    if len(controllable) != len(scenes):
        raise ValueError(f"controllable has {len(controllable)} entries for {len(scenes)} scenes")
    allowed: dict[str, set[int] | None] = {}
    for scene, mask in zip(scenes, controllable, strict=True):
        allowed[scene.scene_id] = None if mask is None else set(np.asarray(scene.vehicle_ids)[mask].tolist())
    unknown = sorted({d.scene_id for d in demos} - set(allowed))
    if unknown:
        raise ValueError(f"demonstrations of scenes not given: {', '.join(unknown[:3])}")
    return [d for d in demos if allowed[d.scene_id] is None or d.vehicle_id in allowed[d.scene_id]]  # type: ignore[operator]
