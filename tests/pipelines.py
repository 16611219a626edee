"""Pipeline texts shared by the runner tests: a scripted operator drives the ideal arm."""

from __future__ import annotations

from pathlib import Path

from assistio import config
from assistio.config import PipelineConfig

BASE = """
[pipeline]
rate = {rate}
max_command_age = {max_age}
status = false
clock = "{clock}"

[sim.world]
arm = "generic-6dof"
scene = "empty"
rate_hz = 1000.0
q0 = [0.0, -1.2, 1.6, -1.97, -1.57, 0.0]

[interface]
plugin = "{interface}"
rate_hz = {rate}
steps = [{{ t = 0.0, channels = [0.5, 0.0, 0.3, 0.0, 0.0, 0.0] }}]

[[filters]]
plugin = "axes-to-twist"
linear_scale = 0.1

{filters}

[arm]
plugin = "{arm}"
"""


def pipeline(
    tmp_path: Path,
    filters: str = "",
    *,
    rate: float = 100.0,
    max_age: float = 0.05,
    interface: str = "scripted",
    arm: str = "ideal-arm",
    extra: str = "",
    clock: str = "real",
) -> PipelineConfig:
    text = BASE.format(
        rate=rate, max_age=max_age, filters=filters, interface=interface, arm=arm, clock=clock
    ) + extra
    path = tmp_path / "pipeline.toml"
    path.write_text(text)
    return config.load(path)


#: A UR5e emulated over loopback RTDE, moved by a scripted operator (real time only).
UR_PIPELINE = """
[pipeline]
rate = 100
max_command_age = 0.05
status = false

[sim.ur]
plugin = "ur5e"
rtde_port = 0
dashboard_port = 0
script_port = 0

[interface]
plugin = "scripted"
rate_hz = 100
steps = [{ t = 0.0, channels = [0.5, 0.0, 0.0, 0.0, 0.0, 0.0] }]

[[filters]]
plugin = "axes-to-twist"
linear_scale = 0.1

[arm]
plugin = "ur5e"
sim = "ur"
"""
