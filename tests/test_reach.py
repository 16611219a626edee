"""The sip/puff reach pipeline: a simulated user, the Breeze, the standard map, modal control.

The runs are real time at 120 Hz (about 25 s able-bodied, 50 s moderate, 45 s severe
with a 15 s timeout per goal); `pytest -s` shows their reports.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from assistio import logs, schemas
from assistio.errors import ConfigurationError
from assistio.kinematics import KinematicModel
from assistio.runner import EXIT_ERROR, EXIT_OK, RunResult
from assistio_sims import cli, reach
from assistio_sims.operators.modal_policy import Goal, pose_error
from assistio_sims.operators.sip_puff_user import GoalResult, SipPuffUserConfig

Q0 = np.array([0.0, -1.5708, 1.5708, -1.5708, -1.5708, 0.0])


def user_options(cfg: object) -> SipPuffUserConfig:
    options = reach.user_stage(cfg).options  # type: ignore[arg-type]
    assert isinstance(options, SipPuffUserConfig)
    return options


def test_the_shipped_pipeline_has_three_goals_the_arm_reaches_from_its_start() -> None:
    options = user_options(reach.load())
    assert len(options.goals) == 3
    model = KinematicModel.from_device("generic-6dof")
    q = Q0.copy()
    start = model.forward(q)
    for spec in options.goals:
        target = Goal.from_rpy(spec.position, spec.rpy)
        error = pose_error(target, start.translation, start.rotation)
        assert 0.05 < np.linalg.norm(error[:3]) < 0.2  # near, but a real move
        for _ in range(300):  # resolved-rate IK along the way, as the safety stage does
            pose = model.forward(q)
            twist = 5.0 * pose_error(target, pose.translation, pose.rotation)
            q = q + model.twist_to_joint_velocity(q, twist, 0.01) * 0.01
            assert np.linalg.svd(model.jacobian(q), compute_uv=False)[-1] > 0.1
        pose = model.forward(q)
        np.testing.assert_allclose(
            pose_error(target, pose.translation, pose.rotation), 0, atol=1e-4
        )
        start = pose


def test_load_overrides_severity_seed_and_timeout() -> None:
    options = user_options(reach.load(severity="moderate", seed=7, timeout=12.5))
    assert (options.severity, options.seed, options.timeout_s) == ("moderate", 7, 12.5)
    with pytest.raises(ConfigurationError, match="severity"):
        reach.load(severity="heroic")


def test_a_pipeline_without_a_user_is_a_configuration_error(tmp_path: Path) -> None:
    path = tmp_path / "no_user.toml"
    path.write_text(
        reach.PIPELINE.read_text().split("[sim.user]")[0]
        + '[interface]\nplugin = "scripted"\nsteps = [{ t = 0.0, channels = [0.0] }]\n'
        + '[arm]\nplugin = "ideal-arm"\n'
    )
    assert cli.main(["reach", str(path)]) == EXIT_ERROR


def test_report_says_reached_or_timed_out_with_time_and_switches() -> None:
    results = [
        GoalResult(0, True, 12.34, 5, 1, 0, 0.01, 0.02),
        GoalResult(1, False, 30.0, 20, 9, 2, 0.05, 0.31),
    ]
    run = RunResult(130, "interrupted by SIGTERM", None)
    report = reach.ReachReport("severe", 3, 3, results, run, finished=False)
    text = reach.format_report(report)
    assert "goal 1: reached" in text and "12.3 s" in text
    assert "5 intended (0 missed), 1 unintended" in text
    assert "goal 2: timed out" in text and "0.050 m and 0.31 rad off" in text
    assert "goal 3: not started" in text
    assert "1/3 goals reached" in text and "25 intended, 10 unintended" in text
    assert "run failed: interrupted by SIGTERM" in text
    assert report.exit_code == 130
    finished = reach.ReachReport("severe", 3, 2, results, run, finished=True)
    assert finished.exit_code == EXIT_OK and "run failed" not in reach.format_report(finished)


@pytest.mark.slow
@pytest.mark.parametrize("severity", ["able-bodied", "moderate"])
def test_reaches_all_three_goals(severity: str, tmp_path: Path) -> None:
    record = tmp_path / "reach.mcap"
    report = reach.run(reach.load(severity=severity), record=record)
    print("\n" + reach.format_report(report))
    assert report.exit_code == EXIT_OK, report.run.reason
    assert report.finished and len(report.results) == 3
    assert all(r.reached for r in report.results), reach.format_report(report)
    assert all(r.intended_switches >= 1 for r in report.results)
    # Every frame records what the user was doing.
    last = None
    for _, _, frame in logs.iter_messages(record, [schemas.FRAME_TOPIC]):
        last = frame["annotations"]["sim.user"]
    assert last is not None and last["reached"] == 3


@pytest.mark.slow
def test_severe_times_out_and_reports_instead_of_failing(
    capsys: pytest.CaptureFixture[str],
) -> None:
    code = cli.main(["reach", "--severity", "severe", "--timeout", "15"])
    out = capsys.readouterr().out
    with capsys.disabled():
        print("\n" + out)
    assert code == EXIT_OK
    assert "timed out" in out
    assert out.count("goal ") >= 3 and "run failed" not in out
