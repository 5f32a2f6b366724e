"""The arena's hot physics calls, straight into Chipmunk through pymunk's own cffi bindings.

pymunk wraps each Chipmunk call in Python: a segment query builds a result object with
two vectors (3.0 µs against Chipmunk's 0.9 µs, measured on the 2-core EPYC host of
``benchmarks/env_speed.py``), a space step does its bookkeeping of deferred additions,
removals and callbacks (4.0 µs against 1.4 µs), a pose read builds a ``Vec2d``. An
arena step makes about thirty such calls, so the wrappers cost more than a tenth of it.

The functions here call the C functions that pymunk's API calls, or (the point query, the
bare steps, taking parts out of a space and putting them back) ones that make the same
tests or leave the space as pymunk's calls would, so every result is the same to the last
bit (the tests compare them with pymunk's API, and the episodes with their recorded
hashes). Where pymunk's bindings lack a function (another pymunk release), each falls back
to pymunk's public API.
"""

from __future__ import annotations

import math

import pymunk

_NAMES = (
    "cpSpaceSegmentQueryFirst",
    "cpSpacePointQueryNearest",
    "cpSpaceStep",
    "cpSpaceAddBody",
    "cpSpaceAddShape",
    "cpSpaceRemoveBody",
    "cpSpaceRemoveShape",
    "cpBodyGetPosition",
    "cpBodyGetAngle",
    "cpBodySetVelocity",
    "cpBodySetAngularVelocity",
    "cpBodySetPosition",
    "cpBodySetAngle",
)
try:
    from pymunk._chipmunk import ffi, lib

    DIRECT = all(hasattr(lib, name) for name in _NAMES)
except ImportError:  # another pymunk: its public API throughout
    DIRECT = False


class SpaceQueries:
    """Segment and point queries of one pymunk space that return only what the arena reads:
    how far along a segment the first hit is, and whether any shape is near a point."""

    def __init__(self, space: pymunk.Space) -> None:
        self.space = space
        if DIRECT:
            self._space = space._space
            self._segment_info = ffi.new("cpSegmentQueryInfo *")

    def __getstate__(self) -> dict:  # Chipmunk's pointers do not pickle: the space does
        return {"space": self.space}

    def __setstate__(self, state: dict) -> None:
        self.__init__(state["space"])

    def first_hit(
        self, start: tuple[float, float], end: tuple[float, float], radius: float, shape_filter
    ) -> float | None:
        """The fraction (0..1) of the way from ``start`` to ``end`` (m) at which a disc of
        ``radius`` (m) first touches a shape that ``shape_filter`` lets through, or None;
        pymunk's ``segment_query_first(...).alpha``."""
        if not DIRECT:
            hit = self.space.segment_query_first(start, end, radius, shape_filter)
            return None if hit is None else hit.alpha
        info = self._segment_info
        shape = lib.cpSpaceSegmentQueryFirst(self._space, start, end, radius, shape_filter, info)
        return None if shape == ffi.NULL else info.alpha

    def any_within(self, point: tuple[float, float], distance: float, shape_filter) -> bool:
        """Whether a shape that ``shape_filter`` lets through is closer than ``distance`` (m)
        to ``point``: ``bool(space.point_query(...))``, without the list of hits. Chipmunk's
        nearest-shape query makes the same test (``distance < max_distance``) of each shape."""
        if not DIRECT:
            return bool(self.space.point_query(point, distance, shape_filter))
        return lib.cpSpacePointQueryNearest(self._space, point, distance, shape_filter, ffi.NULL) != ffi.NULL


def step_space(space: pymunk.Space, dt: float) -> None:
    """Chipmunk's step of ``dt`` seconds, without pymunk's bookkeeping: call it only between
    two calls of ``space.step`` that had nothing added, removed or called back in between
    (a substep of the arena's control step), or after :func:`needs_pymunk_step` said no."""
    if DIRECT:
        lib.cpSpaceStep(space._space, dt)
    else:
        space.step(dt)


_BOOKKEEPING = (
    "_bodies_to_check",
    "_removed_shapes",
    "_add_later",
    "_remove_later",
    "_post_step_callbacks",
    "_handlers",
)
_CAN_TELL = DIRECT and all(hasattr(pymunk.Space(), name) for name in _BOOKKEEPING)


def has_collision_handlers(space: pymunk.Space) -> bool:
    """Whether ``space`` has collision handlers, whose callbacks may add or remove objects and
    so need pymunk's step, which locks the space, for every substep; True when it cannot
    tell (another pymunk)."""
    return bool(space._handlers) if _CAN_TELL else True


def needs_pymunk_step(space: pymunk.Space) -> bool:
    """Whether pymunk's ``space.step`` would do more than Chipmunk's step: check bodies added
    since the last step, let go of shapes removed, add or remove objects or run callbacks
    deferred, or lock the space for collision handlers' callbacks. True when it cannot tell
    (another pymunk)."""
    if not _CAN_TELL:
        return True
    return bool(
        space._bodies_to_check
        or space._removed_shapes
        or space._add_later
        or space._remove_later
        or space._post_step_callbacks
        or space._handlers
    )


def body_pose(body: pymunk.Body) -> tuple[float, float, float]:
    """A body's x, y (m) and angle (rad)."""
    if DIRECT:
        position = lib.cpBodyGetPosition(body._body)
        return position.x, position.y, lib.cpBodyGetAngle(body._body)
    x, y = body.position
    return x, y, body.angle


def body_angle(body: pymunk.Body) -> float:
    """A body's angle (rad)."""
    return lib.cpBodyGetAngle(body._body) if DIRECT else body.angle


def set_body_velocity(body: pymunk.Body, vx: float, vy: float, angular: float) -> None:
    """Set a body's velocity (m/s) and angular velocity (rad/s)."""
    if DIRECT:
        lib.cpBodySetVelocity(body._body, (vx, vy))
        lib.cpBodySetAngularVelocity(body._body, angular)
    else:
        body.velocity = (vx, vy)
        body.angular_velocity = angular


def steer(steering: list[tuple[pymunk.Body, pymunk.Body, float]]) -> None:
    """For each (body, control body, speed m/s): set the control body's velocity to ``speed``
    along the body's heading (its angular velocity is left as it is)."""
    if DIRECT:
        get_angle, set_velocity = lib.cpBodyGetAngle, lib.cpBodySetVelocity
        for body, control, speed in steering:
            angle = get_angle(body._body)
            set_velocity(control._body, (speed * math.cos(angle), speed * math.sin(angle)))
    else:
        for body, control, speed in steering:
            angle = body.angle
            control.velocity = (speed * math.cos(angle), speed * math.sin(angle))


def take_out(space: pymunk.Space, objects) -> None:
    """Remove bodies, shapes and constraints from ``space``, as ``space.remove(*objects)``,
    in their order; the bodies and shapes only from Chipmunk's space, not from pymunk's books,
    to be put back with :func:`put_back` before anything steps or queries the space (which
    spares pymunk's bookkeeping, most of the cost of taking them out and putting them back).
    """
    if not DIRECT:
        space.remove(*objects)
        return
    for thing in objects:
        if isinstance(thing, pymunk.Body):
            lib.cpSpaceRemoveBody(space._space, thing._body)
        elif isinstance(thing, pymunk.Shape):
            lib.cpSpaceRemoveShape(space._space, thing._shape)
        else:
            space.remove(thing)


def put_back(space: pymunk.Space, objects) -> None:
    """Add back bodies and shapes taken out with :func:`take_out`, and new constraints, in the
    order of ``space.add(*objects)``: the bodies first, then the rest in their order."""
    if not DIRECT:
        space.add(*objects)
        return
    for thing in objects:
        if isinstance(thing, pymunk.Body):
            lib.cpSpaceAddBody(space._space, thing._body)
    for thing in objects:
        if isinstance(thing, pymunk.Shape):
            lib.cpSpaceAddShape(space._space, thing._shape)
        elif not isinstance(thing, pymunk.Body):
            space.add(thing)


def place_body(body: pymunk.Body, x: float, y: float, angle: float) -> None:
    """Put a body at (x, y) m with ``angle`` (rad), at rest. The angle is set first: Chipmunk
    places a body through its rotation, which a body that diverged (a NaN angle) has lost.
    For the arena's bodies, whose centre of gravity is their origin, the order changes no
    bit of the pose."""
    if DIRECT:
        lib.cpBodySetAngle(body._body, angle)
        lib.cpBodySetPosition(body._body, (x, y))
        set_body_velocity(body, 0.0, 0.0, 0.0)
    else:
        body.angle = angle
        body.position = (x, y)
        body.velocity = (0.0, 0.0)
        body.angular_velocity = 0.0
