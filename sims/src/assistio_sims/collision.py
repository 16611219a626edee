"""Distance and contact between the arm's collision geometries and the scene's objects.

The scene objects are added to a private copy of the arm's pinocchio `GeometryModel`,
fixed to the universe, with one collision pair per (arm geometry, object); pinocchio then
runs every coal query in C++ with the solvers and requests it keeps per pair, which is what
makes checking each step of a 1 kHz world affordable.

A graspable object can be moved (`move`) and held (`hold`): a held object is in the hand,
so its pairs with the arm are switched off and its pairs with the rest of the scene on.
"""

from __future__ import annotations

from collections.abc import Iterable
from fnmatch import fnmatchcase

import coal
import numpy as np
import pinocchio as pin

from assistio.kinematics import KinematicModel
from assistio.scene import Box, Cylinder, Plane, Scene, SceneObject, Sphere

Pair = tuple[str, str]
"""(arm collision geometry or held object, scene object), e.g. ("forearm_link_0", "table")."""

# Below this distance a pair might touch, so coal's exact boolean test decides; above it
# the pair certainly does not, and the collision query is skipped.
_NEAR = 1e-4


def coal_shape(obj: SceneObject) -> coal.CollisionGeometry:
    """The coal primitive of a scene object, in the object's own frame."""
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


class CollisionChecker:
    """Signed distances and contacts of arm-vs-scene pairs at one configuration.

    Pairs matching an allowed contact of the scene or of `allowed_contacts` (fnmatch
    patterns on the geometry or its link name, and on the object name) are never
    checked, and objects with `collide = false` are left out. Pairs of a graspable object
    with the other objects come after the arm's pairs and count only while it is held.
    Not thread safe: one checker per thread.
    """

    def __init__(
        self,
        model: KinematicModel,
        scene: Scene,
        *,
        allowed_contacts: Iterable[tuple[str, str]] = (),
    ) -> None:
        self._model = model.model
        self._data = model.model.createData()
        self._geom_model = model.collision_model.copy()
        # Names, not GeometryObject references: adding objects reallocates pinocchio's vector.
        arm = [
            (g.name, self._model.frames[g.parentFrame].name)
            for g in self._geom_model.geometryObjects
        ]
        allowed = [*scene.allowed_contacts, *allowed_contacts]
        pairs: list[Pair] = []
        self._ids: dict[str, int] = {}
        self._arm_pairs: dict[str, list[int]] = {}  # pairs that count while an object is free
        self._held_pairs: dict[str, list[int]] = {}  # ... and while it is in the hand
        solid = [obj for obj in scene.objects if obj.collide]
        for obj in solid:
            obj_id = self._ids[obj.name] = self._geom_model.addGeometryObject(
                pin.GeometryObject(f"scene/{obj.name}", 0, 0, obj.placement(), coal_shape(obj))
            )
            for arm_id, (geom, link) in enumerate(arm):
                if any(_matches(g, geom, link) and fnmatchcase(obj.name, o) for g, o in allowed):
                    continue
                self._geom_model.addCollisionPair(pin.CollisionPair(arm_id, obj_id))
                self._arm_pairs.setdefault(obj.name, []).append(len(pairs))
                pairs.append((geom, obj.name))
        for held in (obj for obj in solid if obj.graspable):
            for other in solid:
                if other is held or any(
                    fnmatchcase(held.name, g) and fnmatchcase(other.name, o) for g, o in allowed
                ):
                    continue
                self._geom_model.addCollisionPair(
                    pin.CollisionPair(self._ids[held.name], self._ids[other.name])
                )
                self._held_pairs.setdefault(held.name, []).append(len(pairs))
                pairs.append((held.name, other.name))
        self.pairs: list[Pair] = pairs
        self.geometry_links: dict[str, str] = dict(arm)
        self._geom_data = self._geom_model.createData()
        self._active = np.ones(len(pairs), dtype=bool)
        self._held: str | None = None
        for indices in self._held_pairs.values():
            self._activate(indices, False)
        self._distances = np.full(len(pairs), np.inf)
        self._contacts: frozenset[Pair] = frozenset()

    def move(self, name: str, placement: pin.SE3) -> None:
        """Put a scene object at `placement` (world frame) for the next `update`."""
        obj_id = self._ids.get(name)
        if obj_id is not None:  # a `collide = false` object has no geometry to move
            self._geom_model.geometryObjects[obj_id].placement = placement

    def hold(self, name: str | None) -> None:
        """Make `name` the object in the hand (None: nothing held)."""
        if name == self._held:
            return
        for obj, on in ((self._held, False), (name, True)):
            if obj is not None:
                self._activate(self._arm_pairs.get(obj, []), not on)
                self._activate(self._held_pairs.get(obj, []), on)
        self._held = name

    def _activate(self, indices: list[int], on: bool) -> None:
        for k in indices:
            self._active[k] = on
            if on:
                self._geom_data.activateCollisionPair(k)
            else:
                self._geom_data.deactivateCollisionPair(k)

    def update(self, q: np.ndarray) -> None:
        """Place the arm at `q` and recompute every pair's distance and contact."""
        if not self.pairs:
            return
        pin.computeDistances(
            self._model, self._data, self._geom_model, self._geom_data, np.asarray(q, dtype=float)
        )
        results = self._geom_data.distanceResults
        distances = self._distances
        for k in range(len(self.pairs)):
            distances[k] = results[k].min_distance
        distances[~self._active] = np.inf  # stale results of switched-off pairs
        near = np.flatnonzero(distances < _NEAR)
        self._contacts = frozenset(
            self.pairs[k]
            for k in near
            if pin.computeCollision(self._geom_model, self._geom_data, int(k))
        )

    def distance_array(self) -> np.ndarray:
        """Signed distances (m, negative when penetrating), in the order of `pairs`."""
        return self._distances.copy()

    def distances(self) -> dict[Pair, float]:
        return {pair: float(d) for pair, d in zip(self.pairs, self._distances, strict=True)}

    def min_distance(self) -> float:
        """The smallest distance over all pairs; inf when nothing is checked."""
        return float(self._distances.min()) if self.pairs else float("inf")

    def closest_pair(self) -> Pair | None:
        return self.pairs[int(np.argmin(self._distances))] if self.pairs else None

    def in_contact(self) -> frozenset[Pair]:
        """The pairs that touch or penetrate at the last `update`."""
        return self._contacts


def _matches(pattern: str, geometry: str, link: str) -> bool:
    return fnmatchcase(geometry, pattern) or fnmatchcase(link, pattern)
