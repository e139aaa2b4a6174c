"""Typed configuration of the simulated worlds: built-ins, corridor_loop, the generated family.

YAML holds the values (``configs/world/*.yaml``), these frozen dataclasses their meaning;
``__post_init__`` rejects what a schema cannot express, naming the field.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from slam_ann.errors import ConfigError
from slam_ann.typed_config import require_positive, set_tuple

GENERATED = "generated"  # WorldConfig.name of the generated building family
BUILTIN_WORLDS = ("turtlebot3_world", "turtlebot3_house", "corridor_loop", GENERATED)
MAP_WORLD = "map"  # WorldConfig.name of a world loaded from a map_server PGM + YAML


@dataclass(frozen=True)
class CorridorLoopConfig:
    """The generated office wing: a rectangular corridor loop around a block of rooms.

    The outer wall's inner faces span ``[0, length] x [0, width]``; a corridor of
    ``corridor_width`` runs all round inside it, around an inner block split into
    ``rooms_per_side`` rooms along each long side. Rooms not listed in ``closed_rooms`` (numbered
    0..rooms_per_side-1 along the south side, then the north side, west to east) open onto the
    corridor through a doorway of ``doorway_width``; each room holds a desk. Pilasters of
    ``pilaster_size`` (along the wall, depth into the corridor) stand on the outer wall every
    ``pilaster_spacing`` so that a 3.5 m lidar sees features along the corridor's axis.
    The default route starts ``start_offset`` east of the south-west corner on the south
    corridor's centre line, drives the loop once anticlockwise and ``route_overlap`` beyond its
    start so that the loop closes.
    """

    length: float = 43.0
    width: float = 16.0
    corridor_width: float = 2.0
    wall_thickness: float = 0.2
    rooms_per_side: int = 8
    doorway_width: float = 0.9
    closed_rooms: tuple[int, ...] = (2, 5, 9, 14)
    pilaster_spacing: float = 3.0
    pilaster_size: tuple[float, float] = (0.3, 0.15)
    desk_size: tuple[float, float] = (1.2, 0.6)
    start_offset: float = 4.0
    route_overlap: float = 8.0

    def __post_init__(self) -> None:
        p = "world.corridor"
        require_positive(
            p, self, "length", "width", "corridor_width", "wall_thickness", "doorway_width"
        )
        require_positive(p, self, "pilaster_spacing", "rooms_per_side", "start_offset")
        set_tuple(self, "pilaster_size", 2, p)
        set_tuple(self, "desk_size", 2, p)
        object.__setattr__(self, "closed_rooms", tuple(int(i) for i in self.closed_rooms))
        if self.route_overlap < 0:
            raise ConfigError(f"{p}.route_overlap must be >= 0, got {self.route_overlap}")
        block_depth = self.width - 2.0 * self.corridor_width
        if block_depth <= 2.0 * self.wall_thickness or self.length <= 2 * self.corridor_width:
            raise ConfigError(
                f"{p}: length {self.length} and width {self.width} leave no room for the inner "
                f"block inside corridors of {self.corridor_width} m"
            )
        room_w = (self.length - 2.0 * self.corridor_width) / self.rooms_per_side
        if self.doorway_width >= room_w - 2.0 * self.wall_thickness:
            raise ConfigError(
                f"{p}.doorway_width {self.doorway_width} m does not fit rooms {room_w:.2f} m wide"
            )
        if self.pilaster_size[1] >= self.corridor_width / 2:
            raise ConfigError(
                f"{p}.pilaster_size depth {self.pilaster_size[1]} m blocks half the corridor"
            )
        bad = [i for i in self.closed_rooms if not 0 <= i < 2 * self.rooms_per_side]
        if bad:
            raise ConfigError(
                f"{p}.closed_rooms must be in [0, {2 * self.rooms_per_side - 1}], got {bad}"
            )
        if self.start_offset >= self.length - self.corridor_width:
            raise ConfigError(f"{p}.start_offset {self.start_offset} m is beyond the corridor")


def _range(obj: Any, name: str, prefix: str, low: float = 0.0) -> None:
    # A (min, max) pair with low < min <= max.
    set_tuple(obj, name, 2, prefix)
    lo, hi = getattr(obj, name)
    if not (lo > low and lo <= hi):
        raise ConfigError(
            f"{prefix}.{name} must be [min, max] with {low} < min <= max, got {[lo, hi]}"
        )


@dataclass(frozen=True)
class BuildingConfig:
    """The generated building family (``slam_ann.sim.building``): what ``world.seed`` draws from.

    A floor of ``length_range`` x ``width_range`` (m, inner faces of the outer wall) holds a grid
    of room blocks with corridors all round each (so every block is a loop); corridor widths are
    drawn from ``corridor_width_range``. Blocks aim at ``block_length_range`` along x and
    ``block_depth_range`` along y, at most ``max_blocks`` ``(x, y)`` and ``max_loops`` in all;
    a block at least ``two_row_depth`` deep holds two rows of rooms, each room
    ``room_width_range`` wide with a ``doorway_width`` door, closed (no door) with probability
    ``closed_fraction``, an end room opening onto the end corridor with ``end_door_probability``.
    With ``featureless_probability`` one corridor stretch of ``featureless_length_range`` m has
    no doorway, pilaster or pillar (a corridor whose axis a short-range lidar cannot fix). The
    outer wall carries pilasters ``pilaster_size`` (along, depth; m) every
    ``pilaster_spacing_range`` m on each face with ``pilaster_probability``; corridors at least
    ``pillar_min_corridor`` wide hold free-standing pillars (side ``pillar_size_range``, every
    ``pillar_spacing_range`` m) with ``pillar_probability``. Each room holds a desk of
    ``desk_size`` and ``clutter_per_room`` (min, max) round bins or pots of
    ``clutter_radius_range`` m. Walls are ``wall_thickness`` thick. The default route starts
    ``start_offset`` m east of the south-west corridor crossing and drives every corridor, then
    ``route_overlap`` m past its start.
    """

    length_range: tuple[float, float] = (20.0, 80.0)
    width_range: tuple[float, float] = (15.0, 50.0)
    corridor_width_range: tuple[float, float] = (1.5, 3.0)
    block_length_range: tuple[float, float] = (18.0, 40.0)
    block_depth_range: tuple[float, float] = (6.0, 13.0)
    max_blocks: tuple[int, int] = (3, 2)
    max_loops: int = 4
    two_row_depth: float = 9.0
    room_width_range: tuple[float, float] = (3.0, 6.0)
    doorway_width: float = 0.9
    closed_fraction: float = 0.25
    end_door_probability: float = 0.5
    featureless_probability: float = 0.5
    featureless_length_range: tuple[float, float] = (20.0, 40.0)
    pilaster_probability: float = 0.6
    pilaster_spacing_range: tuple[float, float] = (2.5, 6.0)
    pilaster_size: tuple[float, float] = (0.3, 0.15)
    pillar_probability: float = 0.5
    pillar_min_corridor: float = 2.4
    pillar_size_range: tuple[float, float] = (0.3, 0.45)
    pillar_spacing_range: tuple[float, float] = (4.0, 8.0)
    desk_size: tuple[float, float] = (1.2, 0.6)
    clutter_per_room: tuple[int, int] = (0, 2)
    clutter_radius_range: tuple[float, float] = (0.12, 0.3)
    wall_thickness: float = 0.2
    start_offset: float = 2.0
    route_overlap: float = 8.0

    def __post_init__(self) -> None:
        p = "world.building"
        for name in (
            "length_range",
            "width_range",
            "corridor_width_range",
            "block_length_range",
            "block_depth_range",
            "room_width_range",
            "featureless_length_range",
            "pilaster_spacing_range",
            "pillar_size_range",
            "pillar_spacing_range",
            "clutter_radius_range",
        ):
            _range(self, name, p)
        set_tuple(self, "pilaster_size", 2, p)
        set_tuple(self, "desk_size", 2, p)
        for name in ("max_blocks", "clutter_per_room"):
            value = tuple(int(v) for v in getattr(self, name))
            if len(value) != 2 or min(value) < 0:
                raise ConfigError(f"{p}.{name} must be 2 integers >= 0, got {list(value)}")
            object.__setattr__(self, name, value)
        if min(self.max_blocks) < 1 or self.clutter_per_room[0] > self.clutter_per_room[1]:
            raise ConfigError(
                f"{p}: max_blocks must be >= 1 each and clutter_per_room [min, max], got "
                f"{list(self.max_blocks)} and {list(self.clutter_per_room)}"
            )
        require_positive(p, self, "max_loops", "two_row_depth", "doorway_width")
        require_positive(p, self, "wall_thickness", "start_offset", "pillar_min_corridor")
        for name in (
            "closed_fraction",
            "end_door_probability",
            "featureless_probability",
            "pilaster_probability",
            "pillar_probability",
        ):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"{p}.{name} must be in [0, 1], got {getattr(self, name)}")
        if self.route_overlap < 0:
            raise ConfigError(f"{p}.route_overlap must be >= 0, got {self.route_overlap}")
        narrowest = self.corridor_width_range[0]
        if (
            self.pilaster_size[1] >= narrowest / 2
            or self.doorway_width >= self.room_width_range[0] - 2 * self.wall_thickness
        ):
            raise ConfigError(
                f"{p}: pilaster depth {self.pilaster_size[1]} m must be under half the narrowest "
                f"corridor ({narrowest} m) and doorway_width {self.doorway_width} m must fit the "
                f"narrowest room ({self.room_width_range[0]} m)"
            )


@dataclass(frozen=True)
class WorldConfig:
    """Which world to simulate.

    ``name``: a built-in world (``turtlebot3_world``, ``turtlebot3_house``, ``corridor_loop``,
    ``generated``) or ``map``, with ``map`` the path of a map_server YAML (its PGM beside it).
    ``resolution`` and ``margin`` (m) set the ground-truth grid; ``corridor`` holds
    corridor_loop's parameters. A ``generated`` building is drawn from the family ``building``
    by ``seed``; ``size`` ``(length, width)`` m fixes its floor (null: drawn too).
    """

    name: str = "turtlebot3_world"
    map: str | None = None
    resolution: float = 0.05
    margin: float = 0.5
    corridor: CorridorLoopConfig = field(default_factory=CorridorLoopConfig)
    seed: int = 0
    size: tuple[float, float] | None = None
    building: BuildingConfig = field(default_factory=BuildingConfig)

    def __post_init__(self) -> None:
        require_positive("world", self, "resolution")
        if self.margin < 0:
            raise ConfigError(f"world.margin must be >= 0, got {self.margin}")
        if self.size is not None:
            set_tuple(self, "size", 2, "world")
            lo_l, hi_l = self.building.length_range
            lo_w, hi_w = self.building.width_range
            if not (lo_l <= self.size[0] <= hi_l and lo_w <= self.size[1] <= hi_w):
                raise ConfigError(
                    f"world.size must be within world.building.length_range {[lo_l, hi_l]} x "
                    f"width_range {[lo_w, hi_w]} m, got {list(self.size)}"
                )
        if self.name == MAP_WORLD:
            if not self.map:
                raise ConfigError("world.name is 'map' but world.map (a map_server YAML) is unset")
        elif self.name not in BUILTIN_WORLDS:
            raise ConfigError(
                f"world {self.name!r} is neither a built-in world {list(BUILTIN_WORLDS)} nor a "
                "map_server YAML path (world=<path/to/map.yaml>)"
            )
