"""`potential-field-safety`: scene objects repel the end effector (the paper's Safety condition).

Every collision object of a scene carries a repulsive potential around it, and nothing
attracts, so the assistance knows no task and no goal: it only bends the user's twist
away from what is near. For each control point p (a sphere of radius `radius` around a
frame of the hand, by default the tool frame) and each object, coal gives the distance
d between sphere and object and the unit normal n pointing from the object to the point.
Within the influence distance d0 the classic repulsive velocity (Khatib 1986, the
negative gradient of U = gain/2 · (1/d − 1/d0)²) is

    v_rep = gain · (1/d − 1/d0) / d² · n        for 0 < d < d0, else 0,

capped at `max_speed` per object (and equal to it for d <= 0, already touching),
summed over every object and point, and the sum capped at `max_speed` again.

Closer than `stop_distance`, the part of the user's motion that points into the object
is removed as well: with u = v + ω × (p − p_tool) the velocity of the control point
under the user's twist (v, ω), a negative u·n is taken out of v, so the point slides
along the object or leaves it but never enters it on the user's command.

The output is v_cut + v_rep (angular part untouched). While the user commands no motion
at all the twist passes unchanged (unless `repel_at_rest`): the assistance bends the
user's motion but never moves the arm on its own, so a hand held still near a surface,
say to close the fingers around a cup on a shelf floor, stays where the user put it.
Repulsion only ever adds velocity along n and the cut only raises u·n, so with one
object in range the output never moves towards it more than the user's twist did.

Control points other than the tool frame (`frames`, e.g. the wrist or finger links)
have their repulsion applied as a translation of the tool: a pure translation moves
every point of the hand by the same vector, so this is exact for frames on the tool's
own link while the orientation is held, and a fair approximation one joint up. Frames
further up the arm are allowed but their motion is not what the tool's is; list only
points of the hand.

`scene` is a shipped scene name, or a `.toml` path relative to the pipeline file (the
folder comes from `StageContext.services.base_dir`). It is the world's scene, in the arm's
base frame (the twist's frame), read once in `setup`: objects are static. Objects with
`collide = false`, graspable objects (they move, and the hand must reach them;
`repel_graspable = true` changes that), and those named by `ignore` (fnmatch patterns,
e.g. the table the arm stands on) repel nothing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from fnmatch import fnmatchcase
from pathlib import Path
from typing import Annotated

import coal
import numpy as np
from pydantic import Field, field_validator, model_validator

from assistio.errors import ConfigurationError
from assistio.filter import Filter, StageContext
from assistio.frame import Frame
from assistio.kinematics import KinematicModel
from assistio.messages import Twist, Vector
from assistio.plugin import PluginConfig
from assistio.scene import Box, Cylinder, Plane, Scene, SceneObject, Sphere, shipped_scenes

Positive = Annotated[float, Field(gt=0)]

# Passes of the stop-distance projection; when two near objects still disagree after
# them (a narrow gap), the user's linear velocity is dropped altogether.
_CUT_PASSES = 4


class PotentialFieldConfig(PluginConfig):
    #: A shipped scene name ("table"), or a TOML path relative to the pipeline file.
    scene: str
    #: d0 (m): objects further than this from a control point do nothing.
    influence_distance: Positive = 0.10
    #: η of v = η (1/d − 1/d0) / d² (m⁴/s): 1e-5 gives 0.04 m/s at d = 5 cm with d0 = 10 cm.
    gain: Positive = 1e-5
    #: Cap (m/s) of each object's repulsion and of their sum.
    max_speed: Positive = 0.10
    #: Closer than this (m), motion of the user into the object is removed.
    stop_distance: Annotated[float, Field(ge=0)] = 0.02
    #: Frames whose spheres are repelled; empty means the arm's tool frame.
    frames: tuple[str, ...] = ()
    #: Radius (m) of the sphere around each control point (the hand's size).
    radius: Annotated[float, Field(ge=0)] = 0.04
    #: Scene objects that never repel (names or fnmatch patterns); each must match one.
    ignore: tuple[str, ...] = ()
    #: Whether graspable objects (the cup) repel too; by default the hand may reach them.
    repel_graspable: bool = False
    #: Whether the field also moves a hand the user holds still (see the module docstring).
    repel_at_rest: bool = False

    @field_validator("scene")
    @classmethod
    def _known_scene(cls, scene: str) -> str:
        # Paths are checked in setup, once the pipeline's folder is known.
        if not _looks_like_path(scene) and scene not in shipped_scenes():
            known = ", ".join(shipped_scenes()) or "none"
            raise ValueError(f"no shipped scene named {scene!r} (shipped: {known})")
        return scene

    @model_validator(mode="after")
    def _ordered(self) -> PotentialFieldConfig:
        if self.stop_distance >= self.influence_distance:
            raise ValueError("stop_distance must be below influence_distance")
        return self


@dataclass(slots=True)
class _Obstacle:
    """A scene object as coal needs it per tick: the distance functor and its fixed pose.

    The functor keeps only raw pointers to its two shapes, so both are held here.
    """

    name: str
    shape: coal.CollisionGeometry
    sphere: coal.Sphere
    distance: coal.ComputeDistance
    transform: coal.Transform3s


def _coal_shape(obj: SceneObject) -> coal.CollisionGeometry:
    """The coal primitive of a scene object, in its own frame (the world's convention)."""
    if isinstance(obj, Box):
        return coal.Box(*obj.size)
    if isinstance(obj, Cylinder):
        return coal.Cylinder(obj.radius, obj.length)
    if isinstance(obj, Sphere):
        return coal.Sphere(obj.radius)
    if isinstance(obj, Plane):
        normal = np.asarray(obj.normal, dtype=float)
        scale = float(np.linalg.norm(normal))
        return coal.Halfspace(normal / scale, obj.offset / scale)
    raise TypeError(f"no coal shape for {type(obj).__name__}")


def repulsive_speed(d: float, d0: float, gain: float, cap: float) -> float:
    """Khatib's |v_rep| = gain (1/d − 1/d0) / d², zero beyond d0, `cap` at contact."""
    if d >= d0:
        return 0.0
    if d <= 0.0:
        return cap
    return min(gain * (1.0 / d - 1.0 / d0) / (d * d), cap)


def _looks_like_path(scene: str) -> bool:
    return scene.endswith(".toml") or "/" in scene or "\\" in scene


def _scale_to_norm(v: Vector, limit: float) -> Vector:
    norm = float(np.linalg.norm(v))
    return v * (limit / norm) if norm > limit else v


class PotentialFieldSafety(Filter):
    """Adds repulsion from near scene objects to the twist and cuts motion into them."""

    Config = PotentialFieldConfig
    reads = ("twist", "state")
    writes = ("twist",)

    def __init__(self, config: PotentialFieldConfig, *, name: str) -> None:
        super().__init__(config, name=name)
        self.settings = config
        self._kinematics: KinematicModel | None = None
        self._frames: list[str] = []
        self._obstacles: list[_Obstacle] = []
        self._request = coal.DistanceRequest()
        self._result = coal.DistanceResult()
        self._point = coal.Transform3s()

    # -- setup -------------------------------------------------------------------------------

    def setup(self, context: StageContext) -> None:
        kinematics = context.arm.kinematics if context.arm is not None else None
        if not isinstance(kinematics, KinematicModel):
            raise ConfigurationError(f"{self.name}: the arm has no kinematic model")
        cfg = self.settings
        frames = list(cfg.frames) or [kinematics.tool_frame]
        for frame in frames:
            if not kinematics.model.existFrame(frame):
                raise ConfigurationError(
                    f"{self.name}: frames: the arm has no frame {frame!r} "
                    f"(tool frame: {kinematics.tool_frame})"
                )
        scene = Scene.load(self._scene_ref(cfg.scene, context.services.base_dir))
        self._kinematics = kinematics
        self._frames = frames
        self._obstacles = self._build(scene)

    @staticmethod
    def _scene_ref(scene: str, base_dir: Path) -> str | Path:
        """Shipped names stay names; relative paths are relative to the pipeline's folder."""
        return base_dir / scene if _looks_like_path(scene) else scene

    def _build(self, scene: Scene) -> list[_Obstacle]:
        """Coal shapes and fixed transforms, once: per tick only the point moves."""
        names = [obj.name for obj in scene.objects]
        for pattern in self.settings.ignore:
            if not any(fnmatchcase(n, pattern) for n in names):
                raise ConfigurationError(
                    f"{self.name}: ignore: {pattern!r} matches no object of scene "
                    f"{scene.name or self.settings.scene!r} (objects: {', '.join(names)})"
                )
        sphere = coal.Sphere(self.settings.radius)
        obstacles = []
        for obj in scene.objects:
            skipped = not obj.collide or (obj.graspable and not self.settings.repel_graspable)
            if skipped or any(fnmatchcase(obj.name, p) for p in self.settings.ignore):
                continue
            placement = obj.placement()
            transform = coal.Transform3s(placement.rotation, placement.translation)
            try:
                shape = _coal_shape(obj)
            except TypeError as exc:
                raise ConfigurationError(f"{self.name}: object {obj.name!r}: {exc}") from None
            distance = coal.ComputeDistance(sphere, shape)
            obstacles.append(_Obstacle(obj.name, shape, sphere, distance, transform))
        return obstacles

    @property
    def obstacles(self) -> list[str]:
        """Names of the objects that repel, after `ignore`."""
        return [o.name for o in self._obstacles]

    # -- tick --------------------------------------------------------------------------------

    def step(self, frame: Frame) -> None:
        twist, state = frame.twist, frame.state
        kinematics = self._kinematics
        if twist is None or state is None or kinematics is None:
            return
        values = twist.values
        # Non-finite input passes untouched, so the safety stage blames its producer.
        if not (math.isfinite(values.sum()) and math.isfinite(state.q.sum())):
            return
        cfg = self.settings
        d0, request, result = cfg.influence_distance, self._request, self._result
        tool = kinematics.forward(state.q).translation.copy()
        repulsion = np.zeros(3)
        near: list[tuple[Vector, Vector]] = []  # (n, p - p_tool) within stop_distance
        nearest, nearest_d, nearest_frame = None, math.inf, None
        for frame_name in self._frames:
            if frame_name == kinematics.tool_frame:
                p = tool
            else:
                p = kinematics.frame_pose(state.q, frame_name).translation.copy()
            self._point.setTranslation(p)
            for obstacle in self._obstacles:
                result.clear()
                d = obstacle.distance(self._point, obstacle.transform, request, result)
                if d < nearest_d:
                    nearest, nearest_d, nearest_frame = obstacle.name, d, frame_name
                if d >= d0:
                    continue
                n = -np.asarray(result.normal)  # coal's normal points from the point to o2
                speed = repulsive_speed(d, d0, cfg.gain, cfg.max_speed)
                repulsion += speed * n
                if d < cfg.stop_distance:
                    near.append((n, p - tool))
        repulsion = _scale_to_norm(repulsion, cfg.max_speed)
        if not (cfg.repel_at_rest or values.any()):
            repulsion[:] = 0.0
        linear, reduced = self._cut(values[:3], values[3:], near)
        out = values.copy()
        out[:3] = linear + repulsion
        frame.twist = Twist(twist.t, out)
        frame.annotate(
            self.name,
            nearest=nearest,
            frame=nearest_frame,
            distance=nearest_d,
            repulsion=float(np.linalg.norm(repulsion)),
            reduced=reduced,
        )

    @staticmethod
    def _cut(v: Vector, omega: Vector, near: list[tuple[Vector, Vector]]) -> tuple[Vector, bool]:
        """The user's linear velocity with every inward point velocity u·n < 0 removed."""
        if not near:
            return v, False
        v = v.copy()
        reduced = False
        for _ in range(_CUT_PASSES):
            violated = False
            for n, r in near:
                inward = float((v + np.cross(omega, r)) @ n)
                if inward < -1e-12:
                    v -= inward * n
                    violated = reduced = True
            if not violated:
                return v, reduced
        return np.zeros(3), True
