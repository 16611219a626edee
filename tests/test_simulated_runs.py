"""Whole pipelines on the simulated clock: faster than real time, and the same every run."""

from __future__ import annotations

import re
import time
from pathlib import Path

import pytest

from assistio import config, logs, schemas
from assistio.errors import ConfigurationError
from assistio.pipeline import check_chain
from assistio.runner import EXIT_OK, Runner
from pipelines import UR_PIPELINE

ROOT = Path(__file__).resolve().parents[1]
ADL = ROOT / "sims" / "studies" / "adl-std-map.toml"


def _simulated(path: Path, tmp_path: Path, name: str) -> Path:
    """A copy of the pipeline at `path` (same folder semantics) on the simulated clock."""
    text = path.read_text()
    text = text.replace("[pipeline]\n", '[pipeline]\nclock = "simulated"\nstatus = false\n', 1)
    out = path.parent / f".{name}-{tmp_path.name}.toml"  # beside it: relative paths hold
    out.write_text(text)
    return out


@pytest.fixture
def adl_simulated(tmp_path: Path):  # type: ignore[no-untyped-def]
    path = _simulated(ADL, tmp_path, "sim")
    yield path
    path.unlink()


def _states(log: Path) -> list[tuple[float, list[float], float]]:
    return [
        (m["t"], m["state"]["q"], m["state"]["gripper"])
        for _, _, m in logs.iter_messages(log, [schemas.FRAME_TOPIC])
    ]


@pytest.mark.slow
def test_the_adl_pipeline_repeats_exactly_on_the_simulated_clock(
    adl_simulated: Path, tmp_path: Path
) -> None:
    runs = []
    for i in range(2):
        cfg = config.load(adl_simulated)
        log = tmp_path / f"run{i}.mcap"
        started = time.monotonic()
        result = Runner(cfg, duration=8.0, record=log).run()
        wall = time.monotonic() - started
        assert result.exit_code == EXIT_OK, result.reason
        runs.append(_states(log))
        # Its speed against real time is benchmarks/loop_rate.py's figure, not CI's.
        print(f"\n8 s of the ADL pipeline in {wall:.1f} s of wall time")
    first, second = runs
    assert len(first) == 960  # 8 s at 120 Hz, exactly: virtual time has no jitter
    assert first[-1][0] - first[0][0] == pytest.approx(959 / 120.0, abs=1e-9)
    assert first == second  # every state of every tick, bit for bit
    # The simulated person did move the arm in those 8 s.
    assert max(abs(a - b) for a, b in zip(first[0][1], first[-1][1], strict=True)) > 0.01


def test_a_real_time_device_is_refused_on_the_simulated_clock(tmp_path: Path) -> None:
    path = tmp_path / "ur.toml"
    path.write_text(UR_PIPELINE.replace("[pipeline]\n", '[pipeline]\nclock = "simulated"\n'))
    with pytest.raises(ConfigurationError) as refused:  # before anything starts
        Runner(config.load(path), duration=1.0).run()
    reason = str(refused.value)
    assert re.search(r"clock: 'simulated' needs simulated devices; .*\[arm\] UR5e", reason)
    assert "[sim.ur] UR5eEmulator" in reason and "scripted" not in reason.lower()


def test_assistio_check_refuses_a_real_time_device_on_the_simulated_clock(
    tmp_path: Path,
) -> None:
    path = tmp_path / "ur.toml"
    path.write_text(UR_PIPELINE.replace("[pipeline]\n", '[pipeline]\nclock = "simulated"\n'))
    with pytest.raises(ConfigurationError, match=r"these run in real time: \[arm\] UR5e, "
                                                 r"\[sim.ur\] UR5eEmulator$"):  # fmt: skip
        check_chain(config.load(path))
    path.write_text(UR_PIPELINE)
    check_chain(config.load(path))  # on the real clock it is fine


def test_an_unknown_clock_is_a_configuration_error(tmp_path: Path) -> None:
    path = tmp_path / "p.toml"
    path.write_text(
        '[pipeline]\nclock = "fast"\n[interface]\nplugin = "scripted"\n'
        'steps = [{ t = 0.0, channels = [0.0] }]\n[arm]\nplugin = "ideal-arm"\n'
    )
    with pytest.raises(config.ConfigurationError, match=r"\[pipeline\] clock"):
        config.load(path)
