"""Grasping by attachment: a closing hand picks up the graspable object between its fingers.

The world is kinematic, so there is no contact mechanics to hold a cup: when the opening
falls below `close_below` with an object's core (a cylinder's axis, a box's long axis, a
sphere's centre) within `tolerance` of the grasp point, the object is fixed to the tool
frame at its relative pose of that moment; opening past `open_above` lets it go. The
gap between the two thresholds keeps a hand hovering at one of them from chattering.

A released object falls straight down, keeping its orientation, until it rests on the
first fixed object below it (1 mm above it, so an object at rest touches nothing); one
released touching or inside something stays where it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

import coal
import numpy as np
import pinocchio as pin

from assistio.scene import Box, Cylinder, Scene, SceneObject
from assistio_sims.collision import coal_shape

_FALL_STEP = 0.005  # m: a coarse sweep step no thinner than any board
_FALL_LIMIT = 3.0  # m: below this an object has left the scene and stops falling
_REST_GAP = 0.001  # m: where a fallen object comes to rest above its support


class GraspEvent(Enum):
    ATTACHED = "attached"
    RELEASED = "released"


@dataclass(frozen=True)
class GraspConfig:
    """When the hand holds: opening thresholds (1 = open) and the grasp point's reach."""

    close_below: float = 0.5
    open_above: float = 0.6
    grasp_point: tuple[float, float, float] = (0.0, 0.0, 0.0)  # tool frame, between fingertips
    tolerance: float = 0.02  # m from the object's core

    def __post_init__(self) -> None:
        if not 0.0 < self.close_below <= self.open_above < 1.0:
            raise ValueError("need 0 < close_below <= open_above < 1")
        if self.tolerance <= 0.0:
            raise ValueError("tolerance must be positive")


class Grasp:
    """Where the scene's graspable objects are, and which one (if any) the hand holds.

    Not thread safe: the world calls `update` under its lock.
    """

    def __init__(self, scene: Scene, config: GraspConfig | None = None) -> None:
        self.config = config or GraspConfig()
        self._objects = {obj.name: obj for obj in scene.graspable()}
        self.poses: dict[str, pin.SE3] = {n: o.placement() for n, o in self._objects.items()}
        self.held: str | None = None
        self._in_hand = pin.SE3.Identity()  # the held object's pose in the tool frame
        self._opening = 1.0
        self._point = np.asarray(self.config.grasp_point, dtype=float)
        self._supports = [
            (coal_shape(obj), _transform(obj.placement()))
            for obj in scene.objects
            if obj.collide and not obj.graspable
        ]

    @property
    def objects(self) -> list[str]:
        return list(self._objects)

    def update(self, tool: pin.SE3, opening: float) -> GraspEvent | None:
        """Follow the hand at `tool` (world frame) with its gripper at `opening`."""
        closing = opening < self.config.close_below <= self._opening
        self._opening = opening
        if self.held is not None:
            if opening > self.config.open_above:
                return self._release()
            self.poses[self.held] = tool * self._in_hand
            return None
        if closing:
            name = self.between_fingers(tool)
            if name is not None:
                self.held = name
                self._in_hand = tool.actInv(self.poses[name])
                return GraspEvent.ATTACHED
        return None

    def between_fingers(self, tool: pin.SE3) -> str | None:
        """The object whose core is nearest the grasp point, if within the tolerance."""
        point = tool.act(self._point)
        best, name = self.config.tolerance, None
        for candidate, obj in self._objects.items():
            distance = _core_distance(obj, self.poses[candidate], point)
            if distance <= best:
                best, name = distance, candidate
        return name

    def _release(self) -> GraspEvent:
        assert self.held is not None
        name, self.held = self.held, None
        self.poses[name] = self._fallen(self._objects[name], self.poses[name])
        return GraspEvent.RELEASED

    def _fallen(self, obj: SceneObject, pose: pin.SE3) -> pin.SE3:
        """Where `obj` released at `pose` comes to rest (see the module docstring)."""
        shape = coal_shape(obj)
        if self._touches(shape, pose, 0.0):
            return pose
        free = 0.0
        while free < _FALL_LIMIT and not self._touches(shape, pose, free + _FALL_STEP):
            free += _FALL_STEP
        if free >= _FALL_LIMIT:
            return _lowered(pose, _FALL_LIMIT)
        blocked = free + _FALL_STEP
        while blocked - free > _REST_GAP / 4.0:
            middle = (free + blocked) / 2.0
            if self._touches(shape, pose, middle):
                blocked = middle
            else:
                free = middle
        return _lowered(pose, max(blocked - _REST_GAP, 0.0))

    def _touches(self, shape: coal.CollisionGeometry, pose: pin.SE3, drop: float) -> bool:
        where = _transform(_lowered(pose, drop))
        request, result = coal.CollisionRequest(), coal.CollisionResult()
        for support, placement in self._supports:
            result.clear()
            if coal.collide(shape, where, support, placement, request, result):
                return True
        return False


def _core_distance(obj: SceneObject, pose: pin.SE3, point: np.ndarray) -> float:
    """Distance from a world point to the object's axis segment (or centre)."""
    local = pose.actInv(point)
    if isinstance(obj, Cylinder):
        axis, half = 2, obj.length / 2.0
    elif isinstance(obj, Box):
        axis = int(np.argmax(obj.size))
        half = obj.size[axis] / 2.0
    else:
        return float(np.linalg.norm(local))
    nearest = np.zeros(3)
    nearest[axis] = np.clip(local[axis], -half, half)
    return float(np.linalg.norm(local - nearest))


def _lowered(pose: pin.SE3, drop: float) -> pin.SE3:
    return pin.SE3(pose.rotation, pose.translation - np.array([0.0, 0.0, drop]))


def _transform(pose: pin.SE3) -> coal.Transform3s:
    return coal.Transform3s(pose.rotation, pose.translation)
