"""Closed loop in one process on the DART plant: tracking, slip handling, determinism."""

import dataclasses
import textwrap

import numpy as np
import pytest

from pcv_sim.experiment import load_experiment, run_mode
from tests.helpers import ROOT

pytestmark = [pytest.mark.dart, pytest.mark.slow]

VEHICLE = ROOT / "configs" / "vehicles" / "paper-4pcv.toml"


def experiment_file(tmp_path, trajectory: str, terrain: str = "", extra: str = "") -> str:
    text = (
        textwrap.dedent(f"""
        name = "test"
        vehicle = "{VEHICLE}"
        seed = 3
        {extra}
        [controller]
        kp = [4.0, 4.0, 4.0]
        kd = [4.0, 4.0, 4.0]
        [trajectory]
        start_pose = [0.0, 0.0, 0.0]
    """)
        + textwrap.dedent(trajectory)
        + textwrap.dedent(terrain)
    )
    path = tmp_path / "experiment.toml"
    path.write_text(text)
    return str(path)


LINE_AND_CIRCLE = """
    [[trajectory.segments]]
    kind = "line"
    duration = 2.0
    speed = 0.3
    ramp = 1.0
    [[trajectory.segments]]
    kind = "circle"
    duration = 2.0
    speed = 0.3
    radius = 1.0
"""


@pytest.fixture(scope="module")
def good_ground(tmp_path_factory):
    path = experiment_file(
        tmp_path_factory.mktemp("good"), LINE_AND_CIRCLE, '[terrain]\nmodel = "uniform"\nmu = 0.8\n'
    )
    return load_experiment(path)


@pytest.mark.parametrize("mode", ["qp", "pinv"])
def test_tracks_line_and_circle_on_good_ground(good_ground, mode):
    """Bound: 1 cm on a 0.3 m/s line then circle; no slip is flagged."""
    record = run_mode(good_ground, mode)
    assert record.error.max() < 0.01
    assert record.subset.all(axis=1).mean() > 0.95  # all 8 joints agree
    assert np.percentile(np.abs(record.slip), 99) < 0.05
    assert record.contact_slip.max() < 0.005  # truth: nobody slips [m/s]
    assert all(s in ("ok", "optimal") for s in record.statuses)


@pytest.fixture(scope="module")
def icy_wheel(tmp_path_factory):
    terrain = """
        [terrain]
        model = "min"
        [[terrain.models]]
        model = "uniform"
        mu = 0.8
        [[terrain.models]]
        model = "scripted"
        [[terrain.models.events]]
        time = 0.0
        wheel = 1
        mu = 0.005
    """
    trajectory = """
        [[trajectory.segments]]
        kind = "sine"
        duration = 4.0
        speed = 0.25
        amplitude = 0.2
        wavelength = 1.5
        ramp = 1.0
    """
    return load_experiment(experiment_file(tmp_path_factory.mktemp("ice"), trajectory, terrain))


def test_wheel_on_ice_is_flagged_and_unloaded(icy_wheel):
    naive, qp = run_mode(icy_wheel, "naive"), run_mode(icy_wheel, "qp")
    # truth: under the naive baseline wheel 1 slips, the others do not
    assert naive.contact_slip[:, 0].mean() > 10 * naive.contact_slip[:, 1:].mean()
    # the estimator (the same in every mode) flags wheel 1's joints and leaves them out
    flagged = np.abs(naive.slip[:, :2]).max(axis=1) > 0.5
    assert flagged.mean() > 0.5
    assert not naive.subset[flagged][:, :2].all(axis=1).any()
    assert np.abs(naive.slip[:, 2:]).mean() < 0.01
    # qp: flagged wheel-1 joints are left out too; less torque on wheel 1 than naive,
    # less slip, better tracking
    flagged = np.abs(qp.slip[:, :2]).max(axis=1) > 0.5
    assert flagged.any() and not qp.subset[flagged][:, :2].all(axis=1).any()
    rms = lambda rec: np.sqrt((rec.torques[:, :2] ** 2).mean())  # noqa: E731
    assert rms(qp) < rms(naive)
    assert qp.contact_slip[:, 0].mean() < naive.contact_slip[:, 0].mean() / 10
    assert qp.error.mean() < naive.error.mean() / 10


def test_same_seed_same_result(good_ground):
    short = dataclasses.replace(good_ground, duration=0.5)
    first, second = run_mode(short, "qp"), run_mode(short, "qp")
    np.testing.assert_array_equal(first.actual, second.actual)
    np.testing.assert_array_equal(first.torques, second.torques)
