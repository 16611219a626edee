"""The controller's protective-stop checks: joint position limits and a workspace box.

A motion is stopped when the next step would take the arm further past a limit than it
already is, so an arm that starts outside a limit may still move back inside.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from assistio.kinematics import KinematicModel

__all__ = ["LimitCheck"]


def _excess(x: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    return np.maximum(np.maximum(lower - x, x - upper), 0.0)


@dataclass
class LimitCheck:
    """Checks a commanded joint velocity `lookahead` seconds ahead."""

    model: KinematicModel
    lookahead: float
    workspace: tuple[np.ndarray, np.ndarray] | None = None

    def violation(self, q: np.ndarray, qd: np.ndarray, tcp: np.ndarray) -> str | None:
        """Why moving at `qd` from `q` (tool at `tcp`) needs a protective stop, or None."""
        if not np.any(qd):
            return None
        model = self.model
        q_next = q + qd * self.lookahead
        grows = _excess(q_next, model.lower, model.upper) > _excess(q, model.lower, model.upper)
        if grows.any():
            joint = model.joint_names[int(np.argmax(grows))]
            return f"joint position limit: {joint}"
        if self.workspace is not None:
            lower, upper = self.workspace
            tcp_next = model.forward(q_next).translation
            if np.any(_excess(tcp_next, lower, upper) > _excess(tcp, lower, upper)):
                return "tool position outside the workspace"
        return None
