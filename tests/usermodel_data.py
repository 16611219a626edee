"""Simulated collections for the user-model tests: a prompt session breathed by a simulated user."""

from __future__ import annotations

import numpy as np

from assistio.usermodel.dataset import ACTIONS, Collection, default_meta
from assistio_sims.operators.confusion import prompt_sequence
from assistio_sims.operators.sip_puff import simulate


def simulated_collection(seconds: float, severity: str = "moderate", seed: int = 0) -> Collection:
    """All samples in the collection phase, no prompt indices (the tests need neither)."""
    session = simulate(prompt_sequence(seconds, seed), severity, seed)
    n = len(session.t)
    return Collection(
        pressure=session.pressure.astype(np.float32),
        t=session.t,
        intended=np.array([ACTIONS.index(a.value) for a in session.intended], np.int8),
        prompt=np.full(n, -1, np.int16),
        phase=np.ones(n, np.int8),
        meta=default_meta(source="simulated", severity=severity, seed=seed),
    )
