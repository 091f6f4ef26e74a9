"""Scene transforms that make more training data out of a recording.

:func:`mirror_scene` reflects a recording left for right, so that every left turn of the data is also a right turn:
recorded roads are not symmetric (US-101's scenes curve left more than right on average). As an augmentation of the
long-horizon recipe it did not help: the learned drivers kept a side bias of their own, whichever way, and drove
US-101 worse at the same budget (``benchmarks/results/long_horizon_ablation_s12/``).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from sb3_psgail.datatypes.roadway import Lane, Roadway
from sb3_psgail.datatypes.scene import Scene

#: appended to the scene id of a mirrored scene, so that it never shares an id with its recording
MIRROR_SUFFIX = "/mirrored"


def mirror_roadway(roadway: Roadway) -> Roadway:
    """The roadway reflected across the x axis: ``y -> -y``, each lane's left and right neighbours swapped.

    Lanes keep their driving order and index, so a vehicle keeps its lane; a lane's Frenet offset, curvature and
    heading change sign, and its left marker becomes its right one.

    :param roadway: the recorded lanes
    :return: a new roadway with the same lanes mirrored
    """
    lanes = tuple(
        Lane(
            centerline=ln.centerline * np.array([1.0, -1.0]),
            width=ln.width.copy(),
            left=ln.right,
            right=ln.left,
            lane_id=ln.lane_id,
        )
        for ln in roadway.lanes
    )
    return Roadway(lanes, name=f"{roadway.name}{MIRROR_SUFFIX}")


def mirror_scene(scene: Scene) -> Scene:
    """The recording reflected left for right: every trajectory and lane across the x axis.

    Positions ``y -> -y`` and headings ``-> -heading``; speeds, sizes, presence and frames are unchanged, so every
    vehicle drives the same distances along its lane at the same speeds, with its lateral motion reversed. The result
    has its own scene id (``scene_id`` + :data:`MIRROR_SUFFIX`) and records ``meta["mirrored_from"]``.

    :param scene: a recording; a scene that is already a mirror image is refused (mirror the original instead)
    :return: the mirrored scene, validated
    :raises ValueError: if ``scene`` is itself a mirrored scene
    """
    if scene.scene_id.endswith(MIRROR_SUFFIX):
        raise ValueError(f"scene {scene.scene_id!r} is already mirrored; mirror its recording instead")
    return dataclasses.replace(
        scene,
        scene_id=f"{scene.scene_id}{MIRROR_SUFFIX}",
        roadway=mirror_roadway(scene.roadway),
        y=np.where(scene.present, -scene.y, np.nan),
        heading=np.where(scene.present, -scene.heading, np.nan),
        meta={**scene.meta, "mirrored_from": scene.scene_id},
    ).validate()


def with_mirror_images(scenes: list[Scene]) -> list[Scene]:
    """Each scene followed by its mirror image (twice as many scenes, in that order)."""
    return [s for scene in scenes for s in (scene, mirror_scene(scene))]
