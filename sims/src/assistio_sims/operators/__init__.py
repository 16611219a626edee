"""Simulated operators: seeded, deterministic models of people using an interface."""

from assistio_sims.operators.sip_puff import (
    PROFILES,
    Severity,
    SimulatedSession,
    SipPuffOperator,
    SipPuffProfile,
    simulate,
)

__all__ = [
    "PROFILES",
    "Severity",
    "SimulatedSession",
    "SipPuffOperator",
    "SipPuffProfile",
    "simulate",
]
