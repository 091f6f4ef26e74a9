"""CommonRoad lanelets, and how they are chained into the lanes of a :class:`~sb3_psgail.datatypes.roadway.Roadway`.

The geometry half of the CommonRoad loader (:mod:`sb3_psgail.data.commonroad` reads the XML and assembles the scene,
and still imports every name defined here).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from sb3_psgail.datatypes.errors import GeometryError
from sb3_psgail.datatypes.roadway import Lane, Roadway

#: A successor must start this close to where its predecessor ends to be joined into one lane. Units: m
MAX_SUCCESSOR_GAP = 1.0
#: Consecutive centreline points closer than this (the shared end point of two chained lanelets) are merged. Units: m
JOIN_TOLERANCE = 1e-6


@dataclass(frozen=True)
class Lanelet:
    """One CommonRoad lanelet, as read from the file.

    :param lanelet_id: the lanelet's ``id``
    :param left_bound: (num_points, 2) float64 left boundary in driving order. Units: m
    :param right_bound: (num_points, 2) float64 right boundary, same number of points. Units: m
    :param predecessors: ids of the ``predecessor`` lanelets, in file order
    :param successors: ids of the ``successor`` lanelets, in file order
    :param adjacent_left: id of the ``adjacentLeft`` lanelet with ``drivingDir="same"``, -1 if none
    :param adjacent_right: id of the ``adjacentRight`` lanelet with ``drivingDir="same"``, -1 if none
    """

    lanelet_id: int
    left_bound: np.ndarray
    right_bound: np.ndarray
    predecessors: tuple[int, ...] = ()
    successors: tuple[int, ...] = ()
    adjacent_left: int = -1
    adjacent_right: int = -1

    @property
    def centerline(self) -> np.ndarray:
        """(num_points, 2) midpoints of the two bounds. Units: m"""
        return (self.left_bound + self.right_bound) / 2

    @property
    def width(self) -> np.ndarray:
        """(num_points,) distance between the bounds at each point. Units: m"""
        return np.linalg.norm(self.left_bound - self.right_bound, axis=1)

    @property
    def length(self) -> float:
        """Arc length of the centreline. Units: m"""
        return float(np.linalg.norm(np.diff(self.centerline, axis=0), axis=1).sum())

    @property
    def polygon(self) -> np.ndarray:
        """(2 * num_points, 2) outline: the left bound forwards, then the right bound backwards. Units: m"""
        return np.concatenate([self.left_bound, self.right_bound[::-1]])


# ----------------------------------------------------------------------------------------------------------------
def lanelet_chains(lanelets: Sequence[Lanelet], path: str = "") -> list[tuple[int, ...]]:
    """Group lanelets into lanes by following successors.

    Rules, so that every lanelet lands in exactly one chain:

    - chains start, in file order, at every lanelet without a predecessor;
    - a chain continues to the first successor (in the order the file lists them) not yet in a chain, and ends where
      there is none; so at a split the first-listed successor continues the lane and the others start lanes of
      their own, and at a merge the lanelet after it joins whichever chain reaches it first;
    - lanelets still left over (the other branches of a split, or a loop with no start) then start chains too,
      preferring one whose predecessors are all placed already, so that a branch starts at its upstream end.

    :param lanelets: the lanelets of one file
    :param path: the file, for messages
    :return: one tuple of lanelet ids per lane, upstream first
    :raises GeometryError: a reference to a lanelet that does not exist, or a successor that does not start where
        its predecessor ends (within :data:`MAX_SUCCESSOR_GAP`)
    """
    by_id: dict[int, Lanelet] = {}
    for ll in lanelets:
        if ll.lanelet_id in by_id:
            raise GeometryError(f"lanelet id {ll.lanelet_id} appears more than once", path)
        by_id[ll.lanelet_id] = ll
    for ll in lanelets:
        refs = [*ll.predecessors, *ll.successors, ll.adjacent_left, ll.adjacent_right]
        missing = [r for r in refs if r != -1 and r not in by_id]
        if missing:
            raise GeometryError(f"lanelet {ll.lanelet_id} refers to lanelet {missing[0]}, which does not exist", path)
    placed: set[int] = set()
    chains: list[tuple[int, ...]] = []

    def walk(start: Lanelet) -> None:
        chain = [start.lanelet_id]
        placed.add(start.lanelet_id)
        cur = start
        while True:
            nxt = next((s for s in cur.successors if s not in placed), None)
            if nxt is None:
                break
            gap = float(np.hypot(*(by_id[nxt].centerline[0] - cur.centerline[-1])))
            if gap > MAX_SUCCESSOR_GAP:
                raise GeometryError(
                    f"lanelet {nxt} is a successor of lanelet {cur.lanelet_id} but starts {gap:.2f} m from its end "
                    f"(expected <= {MAX_SUCCESSOR_GAP} m)",
                    path,
                )
            chain.append(nxt)
            placed.add(nxt)
            cur = by_id[nxt]
        chains.append(tuple(chain))

    for ll in lanelets:
        if not ll.predecessors and ll.lanelet_id not in placed:
            walk(ll)
    while len(placed) < len(lanelets):
        left = [ll for ll in lanelets if ll.lanelet_id not in placed]
        ready = [ll for ll in left if all(p in placed for p in ll.predecessors)]
        walk(ready[0] if ready else left[0])
    return chains


def build_roadway(lanelets: Sequence[Lanelet], path: str = "") -> tuple[Roadway, list[str]]:
    """Build the lanes of a roadway from lanelets.

    Each chain of :func:`lanelet_chains` is one :class:`~sb3_psgail.datatypes.roadway.Lane`: its centreline and widths are
    those of its lanelets end to end (the shared end point counted once), and its ``lane_id`` is the lanelet ids
    joined by ``"-"`` (``"18-16"``).

    Neighbours come from the same-direction ``adjacentLeft``/``adjacentRight`` of *any* lanelet of the chain, since
    an on-ramp's upstream lanelet often has none and only its downstream one names its neighbour. When lanelets of a
    chain name different neighbour lanes, the one adjacent along the greater centreline length wins (ties: the lower
    lane index), and the conflict is reported in the returned notes.

    :param lanelets: the lanelets of one file
    :param path: the file, for messages and the roadway's name
    :return: the roadway and notes on neighbour conflicts (empty when there were none)
    :raises GeometryError: bad references, disconnected successors, a lanelet adjacent to its own lane, or a
        degenerate lane
    """
    by_id = {ll.lanelet_id: ll for ll in lanelets}
    chains = lanelet_chains(lanelets, path)
    lane_of = {lid: i for i, chain in enumerate(chains) for lid in chain}
    notes: list[str] = []
    lanes = []
    for i, chain in enumerate(chains):
        lane_id = "-".join(str(lid) for lid in chain)
        parts: list[np.ndarray] = []
        widths: list[np.ndarray] = []
        for k, lid in enumerate(chain):
            c, w = by_id[lid].centerline, by_id[lid].width
            if k > 0 and np.hypot(*(c[0] - parts[-1][-1])) <= JOIN_TOLERANCE:
                c, w = c[1:], w[1:]
            parts.append(c)
            widths.append(w)
        neighbours = {}
        for side, attr in (("left", "adjacent_left"), ("right", "adjacent_right")):
            votes: dict[int, float] = {}
            for lid in chain:
                ref = getattr(by_id[lid], attr)
                if ref == -1:
                    continue
                j = lane_of[ref]
                if j == i:
                    raise GeometryError(f"lanelet {lid} has adjacent{side.title()} {ref}, which is in its own lane", path)
                votes[j] = votes.get(j, 0.0) + by_id[lid].length
            if not votes:
                neighbours[side] = -1
                continue
            neighbours[side] = min(votes, key=lambda j: (-votes[j], j))
            if len(votes) > 1:
                names = {chains[j][0]: round(v, 1) for j, v in votes.items()}
                notes.append(f"lane {lane_id}: {side} neighbour conflicts (first lanelet: length in m) {names}")
        try:
            lanes.append(Lane(np.concatenate(parts), np.concatenate(widths), neighbours["left"], neighbours["right"], lane_id))
        except ValueError as e:
            raise GeometryError(f"lane {lane_id}: {e}", path) from None
    try:
        return Roadway(tuple(lanes), name=path), notes
    except ValueError as e:
        raise GeometryError(str(e), path) from None
