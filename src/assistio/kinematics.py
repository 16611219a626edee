"""Arm kinematics on pinocchio: FK, Jacobians and a limit-aware twist -> joint velocity map.

Everything is expressed in the description's base frame so a twist from an
interface filter means the same thing on every arm, wherever the URDF root is.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pinocchio as pin

from assistio import devices
from assistio.errors import ConfigurationError

__all__ = ["KinematicModel"]

_LWA = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class KinematicModel:
    """A fixed-base serial arm built from a URDF; one instance per control loop (not thread safe).

    It owns a single ``pin.Data`` that every call reuses, so the 1 kHz hot path
    does not allocate pinocchio workspaces.
    """

    def __init__(
        self,
        urdf: Path,
        tool_frame: str,
        base_frame: str | None = None,
        joints: Sequence[str] | None = None,
    ) -> None:
        """``joints`` names the controlled joints (default: all); the others are locked."""
        urdf = Path(urdf).resolve()
        try:
            self.model: pin.Model = pin.buildModelFromUrdf(str(urdf))
            self.collision_model: pin.GeometryModel = pin.buildGeomFromUrdf(
                self.model, str(urdf), pin.GeometryType.COLLISION, package_dirs=[str(urdf.parent)]
            )
        except (RuntimeError, ValueError, OSError) as exc:
            raise ConfigurationError(f"{urdf}: cannot build kinematic model: {exc}") from None
        self.urdf = urdf
        if joints is not None:
            self._lock_all_but(list(joints))
        self.data: pin.Data = self.model.createData()
        if self.model.nq != self.model.nv:
            raise ConfigurationError(
                f"{urdf}: only revolute/prismatic joints are supported "
                f"(nq={self.model.nq}, nv={self.model.nv}); continuous joints have no limits"
            )
        self.dof: int = self.model.nv
        self.joint_names: list[str] = list(self.model.names)[1:]
        self.lower: np.ndarray = np.array(self.model.lowerPositionLimit, dtype=float)
        self.upper: np.ndarray = np.array(self.model.upperPositionLimit, dtype=float)
        self.velocity_limit: np.ndarray = np.array(self.model.velocityLimit, dtype=float)
        if not np.all(np.isfinite(self.velocity_limit) & (self.velocity_limit > 0.0)):
            raise ConfigurationError(f"{urdf}: every joint needs a positive <limit velocity>")
        self.tool_frame: str = tool_frame
        self.tool_frame_id: int = self._frame_id(tool_frame)
        self.base_frame: str | None = base_frame
        self._base_inv, self._base_rot_t = self._base_transform(base_frame)
        self._frame_ids: dict[str, int] = {tool_frame: self.tool_frame_id}
        self._free_jac = np.zeros((6, self.dof))

    @classmethod
    def from_device(cls, device: str | devices.DeviceDescription) -> KinematicModel:
        """Build the model named by a device description (name or already loaded)."""
        desc = devices.load(device) if isinstance(device, str) else device
        if desc.kinematics is None or desc.urdf is None:
            raise ConfigurationError(f"device {desc.name!r} is not an arm: it has no [kinematics]")
        spec = desc.kinematics
        km = cls(desc.urdf, spec.tool_frame, spec.base_frame, spec.joints)
        if desc.limits is not None and len(desc.limits.joint_velocity) != km.dof:
            raise ConfigurationError(
                f"{desc.path / devices.DESCRIPTION_FILE}: [limits] joint_velocity: "
                f"{len(desc.limits.joint_velocity)} values but {desc.urdf.name} has {km.dof} joints"
            )
        return km

    def _lock_all_but(self, joints: list[str]) -> None:
        """Reduce the model to ``joints``, locking every other joint at 0 clipped into its limits.

        A hand's fingers, say, stay in the URDF (and in the collision model, at the locked
        pose) without becoming degrees of freedom of the arm.
        """
        names = list(self.model.names)[1:]
        missing = [j for j in joints if j not in names]
        if missing:
            raise ConfigurationError(
                f"{self.urdf}: no joint {missing[0]!r} to control; joints: {', '.join(names)}"
            )
        if [n for n in names if n in joints] != joints:
            raise ConfigurationError(f"{self.urdf}: list the controlled joints in URDF order")
        locked = [self.model.getJointId(n) for n in names if n not in joints]
        if not locked:
            return
        reference = np.clip(
            pin.neutral(self.model), self.model.lowerPositionLimit, self.model.upperPositionLimit
        )
        self.model, self.collision_model = pin.buildReducedModel(
            self.model, self.collision_model, locked, reference
        )

    # -- frames -----------------------------------------------------------------------------

    def _frame_id(self, frame: str) -> int:
        if not self.model.existFrame(frame):
            names = ", ".join(f.name for f in self.model.frames)
            raise ConfigurationError(f"{self.urdf}: no frame {frame!r}; frames: {names}")
        return int(self.model.getFrameId(frame))

    def _lookup(self, frame: str | None) -> int:
        if frame is None:
            return self.tool_frame_id
        fid = self._frame_ids.get(frame)
        if fid is None:
            fid = self._frame_ids[frame] = self._frame_id(frame)
        return fid

    def _base_transform(self, base_frame: str | None) -> tuple[pin.SE3 | None, np.ndarray | None]:
        """Precompute world->base once; a base that moves with a joint is a modelling error."""
        if base_frame is None:
            return None, None
        fid = self._frame_id(base_frame)
        frame = self.model.frames[fid]
        if frame.parentJoint != 0:
            raise ConfigurationError(
                f"{self.urdf}: base frame {base_frame!r} moves with joint "
                f"{self.model.names[frame.parentJoint]!r}; it must be fixed to the world"
            )
        placement = frame.placement
        if placement.isIdentity():
            return None, None
        return placement.inverse(), placement.rotation.T.copy()

    # -- kinematics -------------------------------------------------------------------------

    def frame_pose(self, q: np.ndarray, frame: str) -> pin.SE3:
        """Pose of ``frame`` in the base frame."""
        return self._pose(q, self._lookup(frame))

    def forward(self, q: np.ndarray) -> pin.SE3:
        """Tool pose in the base frame."""
        return self._pose(q, self.tool_frame_id)

    def _pose(self, q: np.ndarray, fid: int) -> pin.SE3:
        pin.forwardKinematics(self.model, self.data, np.asarray(q, dtype=float))
        pose = pin.updateFramePlacement(self.model, self.data, fid)
        return self._base_inv * pose if self._base_inv is not None else pin.SE3(pose)

    def jacobian(self, q: np.ndarray, frame: str | None = None) -> np.ndarray:
        """6 x n Jacobian of ``frame`` (default tool): [v of frame origin; ω], in base axes."""
        jac = pin.computeFrameJacobian(
            self.model, self.data, np.asarray(q, dtype=float), self._lookup(frame), _LWA
        )
        if self._base_rot_t is not None:
            jac[:3] = self._base_rot_t @ jac[:3]
            jac[3:] = self._base_rot_t @ jac[3:]
        return jac

    def clamp_position(self, q: np.ndarray) -> np.ndarray:
        """Joint positions clipped into the URDF limits."""
        return np.clip(np.asarray(q, dtype=float), self.lower, self.upper)

    def twist_to_joint_velocity(
        self,
        q: np.ndarray,
        twist: np.ndarray,
        dt: float,
        *,
        damping: float = 0.05,
        singular_threshold: float = 0.05,
        velocity_limit: np.ndarray | None = None,
    ) -> np.ndarray:
        """Joint velocities that best realise a base-frame tool twist [vx vy vz wx wy wz].

        Damped least squares through the SVD: each singular direction with
        σ < ``singular_threshold`` gets damping rising to ``damping`` at σ = 0, so
        near a singularity speeds stay bounded while the well-conditioned
        directions are still tracked exactly.

        A joint that would pass a position limit within ``dt`` is pinned to the
        speed that just reaches the limit; the other joints are re-solved for
        what is left of the twist, so the tool keeps moving as intended where the
        remaining joints can do it. Finally the whole vector is scaled by one
        factor to respect ``velocity_limit`` (default: the URDF limits), which
        keeps the tool's direction of motion instead of bending it as per-joint
        clipping would; scaling down never pushes a joint past its limit.
        """
        if dt <= 0.0:
            raise ValueError(f"dt must be positive, got {dt}")
        q = np.asarray(q, dtype=float)
        twist = np.asarray(twist, dtype=float)
        if q.shape != (self.dof,) or twist.shape != (6,):
            raise ValueError(f"expected q of shape ({self.dof},) and twist of shape (6,)")
        if not (np.all(np.isfinite(q)) and np.all(np.isfinite(twist))):
            raise ValueError("q and twist must be finite")
        limit = self.velocity_limit if velocity_limit is None else np.asarray(velocity_limit)
        if limit.shape != (self.dof,) or not np.all(limit > 0.0):
            raise ValueError(f"velocity_limit must be {self.dof} positive values")
        jac = self.jacobian(q)
        room_up = np.maximum(self.upper - q, 0.0) / dt
        room_down = np.minimum(self.lower - q, 0.0) / dt
        fixed = np.zeros(self.dof, dtype=bool)
        dq = np.zeros(self.dof)
        residual = twist
        for _ in range(self.dof):
            free_jac = self._free_jac
            np.copyto(free_jac, jac)
            free_jac[:, fixed] = 0.0
            step = _damped_solve(free_jac, residual, damping, singular_threshold)
            step[fixed] = 0.0
            candidate = dq + step
            over = ~fixed & ((candidate > room_up) | (candidate < room_down))
            if not over.any():
                dq = candidate
                break
            pinned = np.clip(candidate[over], room_down[over], room_up[over])
            dq[over] = pinned
            fixed |= over
            residual = twist - jac[:, fixed] @ dq[fixed]
        else:
            dq[~fixed] = 0.0
        peak = float(np.max(np.abs(dq) / limit))
        if peak > 1.0:
            dq /= peak
        return dq


def _damped_solve(
    jac: np.ndarray, target: np.ndarray, damping: float, threshold: float
) -> np.ndarray:
    """Selectively damped pseudo-inverse: only near-singular directions are damped."""
    u, s, vt = np.linalg.svd(jac, full_matrices=False)
    lam2 = np.where(s < threshold, damping**2 * (1.0 - (s / threshold) ** 2), 0.0)
    denom = s * s + lam2
    gain = np.divide(s, denom, out=np.zeros_like(s), where=denom > 0.0)
    return vt.T @ (gain * (u.T @ target))
