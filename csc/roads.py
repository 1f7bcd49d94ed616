"""The road types of the paper, and its groupings of them.

A stretch of a drive is *shared* space (no segregation of people and vehicles),
*semi-shared* road (heavy interaction, but a marked vehicle way), *regular* road
(pedestrians on sidewalks), or excluded (turns, speed bumps, static obstacles). The paper's
figures and its speed table pool shared and semi-shared space under "shared"
(`PAPER_GROUPS`). Standard library only: the config and the CLI's help import it.
"""

from __future__ import annotations

from enum import StrEnum


class RoadType(StrEnum):
    """A zone's road type: the three a profile is built for, or `exclude` (left out)."""

    SHARED = "shared"
    SEMI_SHARED = "semi-shared"
    REGULAR = "regular"
    EXCLUDE = "exclude"


UNLABELLED = ""
# Road types a profile can be built for (exclude marks stretches to leave out).
PROFILE_ROADS: tuple[str, ...] = tuple(r.value for r in RoadType if r is not RoadType.EXCLUDE)
# Every label a row can get, unlabelled first: what `segments.road_codes` index into.
ROAD_LABELS: tuple[str, ...] = (UNLABELLED, *(r.value for r in RoadType))

# The paper's groupings: its "shared" pools shared and semi-shared space.
SHARED_ROADS: tuple[str, ...] = (RoadType.SHARED.value, RoadType.SEMI_SHARED.value)
PAPER_GROUPS: dict[str, tuple[str, ...]] = {
    "shared": SHARED_ROADS,
    "regular": (RoadType.REGULAR.value,),
}


def paper_group(road: str) -> str:
    """The paper's group (`shared` or `regular`) of a profile road type; KeyError otherwise."""
    for group, roads in PAPER_GROUPS.items():
        if road in roads:
            return group
    raise KeyError(road)
