"""`scene-world`: publishes a scene's objects and candidate goals as the frame's `world`.

Shared-autonomy filters (goal inference, MPC constraints) read the goals and obstacles
from the frame rather than from a file of their own, so one scene file serves them all,
and the log records what they were told. The scene is static: read once in `setup`.
Goals are named objects or regions of the scene; by default its graspable objects.
"""

from __future__ import annotations

import fnmatch
from dataclasses import replace

import numpy as np
import pinocchio as pin

from assistio.errors import ConfigurationError
from assistio.filter import Filter, StageContext
from assistio.frame import Frame
from assistio.messages import Goal, Pose, World, WorldObject
from assistio.plugin import PluginConfig
from assistio.scene import Box, Cylinder, Plane, Scene, SceneObject, Sphere


class SceneWorldConfig(PluginConfig):
    #: A shipped scene name or a TOML file relative to the pipeline file.
    scene: str
    #: Names of the objects or regions the person may be reaching for (default: every
    #: graspable object, in file order).
    goals: tuple[str, ...] | None = None
    #: Objects left out of the world's obstacles (fnmatch patterns); goals always stay.
    ignore: tuple[str, ...] = ()


def _pose(placement: pin.SE3) -> Pose:
    quaternion = pin.Quaternion(placement.rotation).coeffs()  # x, y, z, w
    return Pose(np.array(placement.translation), np.array(quaternion))


def world_object(obj: SceneObject) -> WorldObject:
    """A scene object as the frame carries it."""
    if isinstance(obj, Box):
        size: tuple[float, ...] = tuple(obj.size)
    elif isinstance(obj, Sphere):
        size = (obj.radius,)
    elif isinstance(obj, Cylinder):
        size = (obj.radius, obj.length)
    else:
        assert isinstance(obj, Plane)
        size = (*obj.normal, obj.offset)
    return WorldObject(obj.name, obj.shape, size, _pose(obj.placement()))


class SceneWorld(Filter):
    """Writes the same `World` every tick, stamped with the tick's time."""

    Config = SceneWorldConfig
    writes = ("world",)

    def __init__(self, config: SceneWorldConfig, *, name: str) -> None:
        super().__init__(config, name=name)
        self._world: World | None = None

    def setup(self, context: StageContext) -> None:
        config: SceneWorldConfig = self.config  # type: ignore[assignment]
        ref = config.scene
        scene = Scene.load(context.services.resolve(ref) if ref.endswith(".toml") else ref)
        names = config.goals if config.goals is not None else [o.name for o in scene.graspable()]
        goals = []
        for goal in names:
            try:
                placed = scene.get(goal)
            except KeyError:
                try:
                    placed = scene.region(goal)  # type: ignore[assignment]
                except KeyError:
                    raise ConfigurationError(
                        f"{self.name}: goals: the scene has no object or region {goal!r}"
                    ) from None
            goals.append(Goal(goal, _pose(placed.placement())))
        objects = tuple(
            world_object(obj) for obj in scene.objects
            if obj.collide and obj.name not in names
            and not any(fnmatch.fnmatchcase(obj.name, p) for p in config.ignore)
        )  # fmt: skip
        self._world = World(0.0, tuple(goals), objects)

    def step(self, frame: Frame) -> None:
        if self._world is None:
            raise ConfigurationError(f"{self.name}: step() before setup()")
        frame.world = replace(self._world, t=frame.t)
