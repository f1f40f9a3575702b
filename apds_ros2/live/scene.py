"""The live view's 3D scene as plain data, from the track and the world's samples (pure: no
ROS, no Foxglove; ``outlet.py`` turns it into foxglove.SceneUpdate messages).

Frames and units (docs/foxglove.md): the world frame ``course`` is the course's screen frame
in metres with z up: x_m = 0.3048 * x_ft, y_m = -0.3048 * y_ft (the screen's y points down,
so it is flipped), and a heading theta (rad, the y-down frame) is the yaw -theta about +z.
The AGV's frame ``agv`` sits at its centre, x along its heading.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from apds_ros2.track.geometry import Track

FT_TO_M = 0.3048
WORLD_FRAME = 'course'
AGV_FRAME = 'agv'
RGBA = tuple[float, float, float, float]
XYZ = tuple[float, float, float]

EDGE_COLOUR: RGBA = (0.85, 0.85, 0.85, 1.0)
CENTRE_COLOUR: RGBA = (1.0, 0.85, 0.2, 1.0)
PATH_COLOUR: RGBA = (0.1, 0.6, 1.0, 1.0)
AGV_COLOUR: RGBA = (0.9, 0.2, 0.2, 1.0)
PICKUP_COLOUR: RGBA = (0.6, 0.4, 0.9, 0.35)
HOUSE_COLOURS: dict[int, RGBA] = {1: (1.0, 0.89, 0.3, 1.0), 2: (0.61, 0.77, 0.24, 1.0),
                                  3: (0.31, 0.76, 0.97, 1.0)}
OTHER_HOUSE: RGBA = (0.8, 0.8, 0.8, 1.0)
HOUSE_SIZE_FT = 22.0           # as the simulator's web page draws them
AGV_SIZE_FT = (10.0, 6.0, 3.0)  # length, width, height: a marker, not the spec's vehicle
EDGE_SPACING_FT = 3.0          # between the points of the track's lines
PATH_MIN_STEP_FT = 0.5         # a driven-path point only when the AGV moved this far
PATH_CHUNK = 100               # points per entity of the driven path (an entity is re-sent
                               # as it grows, so a chunk bounds what one update carries)
PATH_MAX_CHUNKS = 100          # the path kept: the oldest chunk is deleted beyond this
PATH_SEND_EVERY = 5            # points between re-sends of the growing chunk


def to_world(x_ft: float, y_ft: float) -> tuple[float, float]:
    """A course point (ft, screen frame, y down) in the world frame (m, y up)."""
    return x_ft * FT_TO_M, -y_ft * FT_TO_M


def yaw_of(theta: float) -> float:
    """The world frame's yaw (rad, about +z) of a course heading (rad, y-down frame)."""
    return -theta


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by ``yaw`` about +z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


@dataclass(frozen=True)
class Line:
    """A line strip (``closed``: a loop) of world points, metres."""

    points: tuple[XYZ, ...]
    colour: RGBA
    thickness_m: float
    closed: bool = False


@dataclass(frozen=True)
class Box:
    """A box centred at ``centre`` (m), axis-aligned in its entity's frame."""

    centre: XYZ
    size: XYZ
    colour: RGBA


@dataclass(frozen=True)
class Label:
    """A text always facing the viewer."""

    position: XYZ
    text: str
    size_px: float = 14.0


@dataclass(frozen=True)
class Arrow:
    """An arrow from ``tail`` along +x of its entity's frame."""

    tail: XYZ
    length_m: float
    colour: RGBA


@dataclass(frozen=True)
class Entity:
    """One scene entity: its id, its frame and its primitives. ``frame_locked``: it moves
    with its frame (the AGV, carried by the course -> agv transform)."""

    id: str
    frame: str = WORLD_FRAME
    lines: tuple[Line, ...] = ()
    boxes: tuple[Box, ...] = ()
    labels: tuple[Label, ...] = ()
    arrows: tuple[Arrow, ...] = ()
    frame_locked: bool = False


def _ring(track: Track, offset_ft: float) -> tuple[XYZ, ...]:
    """The closed line ``offset_ft`` left of the centreline (0: the centreline itself)."""
    n = max(16, int(track.length / EDGE_SPACING_FT))
    points = []
    for i in range(n):
        s = track.length * i / n
        x, y = track.point_at(s)
        tx, ty = track.tangent_at(s)
        points.append((*to_world(x + offset_ft * ty, y - offset_ft * tx), 0.0))
    return tuple(points)


def _circle(x_ft: float, y_ft: float, radius_ft: float, n: int = 48) -> tuple[XYZ, ...]:
    return tuple((*to_world(x_ft + radius_ft * math.cos(2 * math.pi * i / n),
                            y_ft + radius_ft * math.sin(2 * math.pi * i / n)), 0.01)
                 for i in range(n))


def static_scene(track: Track, arrival_radius_ft: float) -> list[Entity]:
    """What never moves: the track's two edges and centreline, the houses, the pickup station
    (its circle: where the AGV counts as at it)."""
    hw, m = track.half_width, FT_TO_M
    entities = [
        Entity('track/left', lines=(Line(_ring(track, hw), EDGE_COLOUR, 0.3, True),)),
        Entity('track/right', lines=(Line(_ring(track, -hw), EDGE_COLOUR, 0.3, True),)),
        Entity('track/centre', lines=(Line(_ring(track, 0.0), CENTRE_COLOUR, 0.15, True),))]
    side = HOUSE_SIZE_FT * m
    for number, place in track.houses.items():
        x, y = to_world(place.x, place.y)
        entities.append(Entity(f'house/{number}', boxes=(Box(
            (x, y, side / 2), (side, side, side), HOUSE_COLOURS.get(number, OTHER_HOUSE)),),
            labels=(Label((x, y, side * 1.4), f'house {number}'),)))
    p = track.pickup
    x, y = to_world(p.x, p.y)
    entities.append(Entity('pickup', boxes=(Box((x, y, 0.5), (3.0, 3.0, 1.0), PICKUP_COLOUR),),
                           lines=(Line(_circle(p.x, p.y, arrival_radius_ft), PICKUP_COLOUR,
                                       0.2, True),),
                           labels=(Label((x, y, 3.0), 'pickup station'),)))
    return entities


def agv_entity() -> Entity:
    """The AGV: a box with an arrow along its heading, in its own frame."""
    length, width, height = (v * FT_TO_M for v in AGV_SIZE_FT)
    return Entity('agv', frame=AGV_FRAME, frame_locked=True,
                  boxes=(Box((0.0, 0.0, height / 2), (length, width, height), AGV_COLOUR),),
                  arrows=(Arrow((0.0, 0.0, height), length, AGV_COLOUR),))


@dataclass
class PathTrail:
    """The driven path so far as line-strip chunks of at most PATH_CHUNK points; at most
    PATH_MAX_CHUNKS are kept (the oldest dropped). Chunks join: each starts where the last
    ended."""

    chunk: int = PATH_CHUNK
    max_chunks: int = PATH_MAX_CHUNKS
    send_every: int = PATH_SEND_EVERY
    chunks: dict[int, list[XYZ]] = field(default_factory=dict)   # number -> points
    _open: int = 0
    _last: tuple[float, float] | None = None
    _unsent: int = 0

    @staticmethod
    def entity_id(number: int) -> str:
        return f'path/{number}'

    def add(self, x_ft: float, y_ft: float) -> tuple[list[Entity], list[str]]:
        """Note the AGV at (x_ft, y_ft): the entities to (re)send now and the ids to delete.
        A point closer than PATH_MIN_STEP_FT to the last is not kept; the growing chunk goes
        out every ``send_every`` points and when it is full."""
        if self._last is not None and math.hypot(x_ft - self._last[0],
                                                 y_ft - self._last[1]) < PATH_MIN_STEP_FT:
            return [], []
        self._last = (x_ft, y_ft)
        point = (*to_world(x_ft, y_ft), 0.05)
        points = self.chunks.setdefault(self._open, [])
        points.append(point)
        self._unsent += 1
        deleted: list[str] = []
        full = len(points) >= self.chunk
        send = [self.entity(self._open)] if full or self._unsent >= self.send_every else []
        if send:
            self._unsent = 0
        if full:
            self._open += 1
            self.chunks[self._open] = [point]
            while len(self.chunks) > self.max_chunks:
                oldest = min(self.chunks)
                del self.chunks[oldest]
                deleted.append(self.entity_id(oldest))
        return send, deleted

    def entity(self, number: int) -> Entity:
        return Entity(self.entity_id(number),
                      lines=(Line(tuple(self.chunks[number]), PATH_COLOUR, 0.25),))

    def entities(self) -> list[Entity]:
        """Every chunk kept (for a viewer that subscribes late)."""
        return [self.entity(n) for n in sorted(self.chunks) if len(self.chunks[n]) > 1]
