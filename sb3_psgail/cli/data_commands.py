"""Loading the recordings a command names (``--data`` and the loader options), and ``sb3-psgail data``.

Moved out of :mod:`sb3_psgail.cli.main`, which still imports every name.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import numpy as np

from sb3_psgail.cli.config import DataArgs
from sb3_psgail.common.files import partial_path


#: the embedded synthetic traffic of every command without --data: dense traffic with an on-ramp, where keeping
#: one's speed is far from the log (constant velocity drifts into the merging vehicles), so a learned driver can
#: show what it learned
DEMO_TRAFFIC: dict[str, Any] = {"on_ramp": True, "inflow": 0.6, "ramp_inflow": 0.25}
#: how a data argument names the embedded synthetic traffic (``synthetic`` or ``synthetic:SEED``)
SYNTHETIC = "synthetic"


def synthetic_seed(spec: str | None) -> int | None:
    """The seed of a data argument that names the embedded synthetic traffic, else None.

    :param spec: ``None`` (the default traffic, seed 0), ``"synthetic"`` or ``"synthetic:SEED"``, or a path
    :raises ValueError: ``synthetic:`` followed by something that is not a non-negative integer
    """
    if spec is None or spec == SYNTHETIC:
        return 0
    if not spec.startswith(SYNTHETIC + ":"):
        return None
    text = spec[len(SYNTHETIC) + 1 :]
    if not text.isdigit():
        raise ValueError(f"{spec!r}: expected 'synthetic' or 'synthetic:SEED' with SEED an integer >= 0")
    return int(text)


def describe_data(spec: str | None) -> str:
    """A data argument in words, for the first line of a verdict."""
    seed = synthetic_seed(spec)
    if seed is not None:
        return f"the embedded synthetic traffic (dense, with an on-ramp; seed {seed})"
    assert spec is not None
    return ", ".join(spec.split(","))


def load_data(
    path: str | None,
    smoothing_time: float = 0.5,
    *,
    short_tracks: str | None = None,
    ignore_unknown: bool = False,
    units: str = "auto",
) -> list[Any]:
    """Scenes of a path (or of several, separated by commas), or the embedded synthetic traffic.

    :param path: file or folder of recordings, several of them separated by commas, ``"synthetic"`` or
        ``"synthetic:SEED"``, or None (the synthetic traffic of seed 0)
    :param smoothing_time: trajectory smoothing of the loaders. Units: s
    :param short_tracks: NGSIM ``short_tracks`` option (None: the loader's default)
    :param ignore_unknown: skip entries of a folder that are not recordings
    :param units: NGSIM ``units`` option (``"auto"``: the loader's default, which other formats do not take)
    :return: the scenes, in the order of the paths and, within a folder, of the loader (sorted file names)
    """
    seed = synthetic_seed(path)
    if seed is not None:
        from sb3_psgail.data.synthetic import synthetic_scenes

        return list(synthetic_scenes(seed=seed, **DEMO_TRAFFIC))
    assert path is not None
    from sb3_psgail.data.loading import load_scenes

    options: dict[str, Any] = {"smoothing_time": smoothing_time}
    if short_tracks is not None:
        options["short_tracks"] = short_tracks
    if units != "auto":
        options["units"] = units
    scenes: list[Any] = []
    for part in path.split(","):
        if not part.strip():
            raise ValueError(f"--data {path!r}: an empty path between commas")
        try:
            scenes += list(load_scenes(part.strip(), ignore_unknown=ignore_unknown, **options))
        except TypeError as err:  # an option the loader of one of the files does not take: bad input, not a bug
            if str(err).startswith("option(s)"):
                raise ValueError(str(err)) from err
            raise
    return scenes


def _load(args: Any, data: str | None = None) -> list[Any]:
    """The scenes named by a command's ``--data`` (or ``data``, e.g. its ``--val-data``) and loader options."""
    spec = args.data if data is None else data
    return load_data(
        spec, args.smoothing_time, short_tracks=args.short_tracks, ignore_unknown=args.ignore_unknown, units=args.units
    )


def run_data(args: DataArgs) -> None:
    """Inspect, cache or extract demonstrations from recordings."""
    from sb3_psgail.experts.demonstrations import extract_demonstrations, stack_demonstrations

    scenes = _load(args)
    if args.action == "inspect":
        print(f"{'scene':40s} {'vehicles':>8s} {'frames':>7s} {'seconds':>8s} {'lanes':>6s} {'max present':>11s}")
        for s in scenes:
            print(
                f"{s.scene_id[:40]:40s} {s.num_vehicles:8d} {s.num_frames:7d} {s.num_frames * s.dt:8.1f} "
                f"{s.roadway.num_lanes:6d} {int(s.present.sum(axis=0).max()):11d}"
            )
    elif args.action == "cache":
        print(f"loaded and cached {len(scenes)} scenes")
    else:
        demos, report = extract_demonstrations(scenes, return_report=True)
        obs, acts = stack_demonstrations(demos)
        out = Path(args.output or "demos.npz")
        tmp = partial_path(out).with_suffix(".npz")  # numpy adds .npz to a name without it
        try:  # atomically: SIGINT or a full disk leaves the old file or none, not a truncated one
            np.savez_compressed(tmp, observations=obs, actions=acts)
            os.replace(tmp, out)
        finally:
            tmp.unlink(missing_ok=True)
        print(f"wrote {len(obs)} pairs of {len(demos)} vehicles to {out}; {json.dumps(report.as_dict())}")
