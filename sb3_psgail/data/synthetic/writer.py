"""The synthetic recording as NGSIM rows and files: :func:`simulate_traffic`, :func:`generate_ngsim_file`, scenes."""

from __future__ import annotations

import dataclasses
import os
import tempfile
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from sb3_psgail.data.ngsim.constants import FEET, INT_COLUMNS, NO_TIME_HEADWAY, TXT_COLUMNS
from sb3_psgail.data.ngsim.writer import write_ngsim_txt
from sb3_psgail.data.synthetic.config import FRAME_DT, SyntheticConfig
from sb3_psgail.data.synthetic.traffic import _Traffic, run_traffic
from sb3_psgail.datatypes.roadway import Lane, Roadway

if TYPE_CHECKING:
    from sb3_psgail.datatypes.scene import Scene

#: Vehicles seen in fewer frames than this are not written (one frame has no motion; the loader rejects it).
MIN_TRACK_FRAMES = 2


def simulate_traffic(config: SyntheticConfig) -> pd.DataFrame:
    """Run the simulation and return the recorded section in NGSIM columns and units.

    :param config: the settings
    :return: one row per vehicle and frame, columns :data:`~sb3_psgail.data.ngsim.constants.TXT_COLUMNS` (feet, ft/s,
        ft/s², ms), sorted by Vehicle_ID then Frame_ID
    """
    return _to_ngsim_frame(run_traffic(config), config)


def _to_ngsim_frame(sim: _Traffic, config: SyntheticConfig) -> pd.DataFrame:
    """Assemble the recorded rows, add noise, neighbours and headways, and convert to NGSIM units."""
    cols = [np.concatenate(parts) for parts in zip(*sim.rows, strict=True)]
    if len(cols[0]) == 0:  # nobody in view (a road empty on purpose)
        return pd.DataFrame({c: pd.Series(dtype=np.int64 if c in INT_COLUMNS else np.float64) for c in TXT_COLUMNS})
    # a vehicle seen in a single frame (at the first or last frame, or crossing a boundary) carries no motion
    _, inverse, counts = np.unique(cols[0], return_inverse=True, return_counts=True)
    keep = counts[inverse] >= MIN_TRACK_FRAMES
    vid, frame, s, d, speed, acc, lane_id, length, width, cls = (a[keep] for a in cols)
    vid, frame, lane_id, cls = (a.astype(np.int64) for a in (vid, frame, lane_id, cls))
    if config.position_noise > 0:
        s = s + sim.noise_rng.normal(0.0, config.position_noise, len(s))
        d = d + sim.noise_rng.normal(0.0, config.position_noise, len(d))
    local_x, local_y = d / FEET, s / FEET  # Units: ft
    vel = speed / FEET  # Units: ft/s
    # neighbours: within one frame and one lane, the next vehicle ahead precedes
    order = np.lexsort((local_y, lane_id, frame))
    same = (frame[order][1:] == frame[order][:-1]) & (lane_id[order][1:] == lane_id[order][:-1])
    preceding = np.zeros(len(vid), dtype=np.int64)
    following = np.zeros(len(vid), dtype=np.int64)
    space = np.zeros(len(vid))
    preceding[order[:-1][same]] = vid[order[1:][same]]
    following[order[1:][same]] = vid[order[:-1][same]]
    space[order[:-1][same]] = local_y[order[1:][same]] - local_y[order[:-1][same]]  # front to front. Units: ft
    has_lead = preceding > 0
    moving = vel > 1e-6
    time_headway = np.where(has_lead, np.where(moving, space / np.where(moving, vel, 1.0), NO_TIME_HEADWAY), 0.0)
    _, inverse, counts = np.unique(vid, return_inverse=True, return_counts=True)
    df = pd.DataFrame(
        {
            "Vehicle_ID": vid,
            "Frame_ID": frame,
            "Total_Frames": counts[inverse].astype(np.int64),
            "Global_Time": config.start_time_ms + (frame - config.first_frame) * round(FRAME_DT * 1000),
            "Local_X": local_x,
            "Local_Y": local_y,
            "Global_X": local_y,
            "Global_Y": -local_x,
            "v_Length": length / FEET,
            "v_Width": width / FEET,
            "v_Class": cls,
            "v_Vel": vel,
            "v_Acc": acc / FEET,
            "Lane_ID": lane_id,
            "Preceding": preceding,
            "Following": following,
            "Space_Headway": space,
            "Time_Headway": time_headway,
        }
    )
    return df.sort_values(["Vehicle_ID", "Frame_ID"], kind="stable").reset_index(drop=True)


def generate_ngsim_file(path: str | os.PathLike[str], config: SyntheticConfig | None = None) -> Path:
    """Simulate ``config`` and write it as an NGSIM raw trajectories file.

    :param path: the file to write
    :param config: the settings (default :class:`SyntheticConfig`)
    :return: the path written
    """
    return write_ngsim_txt(simulate_traffic(config if config is not None else SyntheticConfig()), path)


def synthetic_roadway(config: SyntheticConfig) -> Roadway:
    """The exact lane geometry of the recorded section, in the loader's frame (x = Local_Y, y = -Local_X, metres).

    :param config: the settings
    :return: straight lanes ``"1"`` … ``"n_lanes"`` from left to right, plus the ramp up to ``ramp_end``
    """
    w = config.lane_width
    lanes = []
    for k in range(config.n_total_lanes):
        end = config.ramp_end if k == config.n_lanes else config.road_length
        y = -(k + 0.5) * w
        lanes.append(
            Lane(
                centerline=np.array([[0.0, y], [end, y]]),
                width=np.full(2, w),
                left=k - 1,
                right=k + 1 if k + 1 < config.n_total_lanes else -1,
                lane_id=str(k + 1),
            )
        )
    return Roadway(tuple(lanes), name=f"synthetic-{config.digest()}")


def synthetic_scenes(
    config: SyntheticConfig | None = None,
    cache_dir: str | os.PathLike[str] | None = None,
    *,
    loader_kwargs: dict[str, Any] | None = None,
    **overrides: Any,
) -> list[Scene]:
    """Generate a synthetic recording and load it through the NGSIM loader, like a real file.

    With ``cache_dir``, the file is kept there under a name derived from the config
    (``trajectories-synthetic-<digest>.txt``) and reused on later calls; without, it is written to a temporary
    directory that is removed once loaded.

    :param config: the settings (default :class:`SyntheticConfig`)
    :param cache_dir: folder to keep the generated file in
    :param loader_kwargs: passed on to :func:`sb3_psgail.data.ngsim.load_ngsim` (``geometry``, ``smoothing_time``,
        ``max_frames_per_scene``)
    :param overrides: fields of ``config`` to replace, e.g. ``seed=3``
    :return: the scenes of the recording
    """
    from sb3_psgail.data.ngsim import load_ngsim  # written alongside; imported late so this module stands alone

    config = config if config is not None else SyntheticConfig()
    if overrides:
        config = dataclasses.replace(config, **overrides)
    kwargs = dict(loader_kwargs or {})
    name = f"trajectories-synthetic-{config.digest()}.txt"
    if cache_dir is not None:
        path = Path(cache_dir) / name
        if not path.exists():
            generate_ngsim_file(path, config)
        return load_ngsim(path, **kwargs)
    with tempfile.TemporaryDirectory(prefix="sb3_psgail_synthetic_") as tmp:
        path = generate_ngsim_file(Path(tmp) / name, config)
        return load_ngsim(path, **kwargs)
