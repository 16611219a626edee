"""assistio-sims: the world simulator, wire-level device emulators and simulated operators.

Nothing here imports a driver: emulators and drivers meet on the wire.
"""
