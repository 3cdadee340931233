"""The compiled Controller against the numpy Controller on recorded closed-loop frames:
the paper's scenario in the DART plant, every mode, 5000 periods each (20,000 frames).

The numpy Controller closes the loop; a compiled Controller of the same mode and
settings is stepped on the same encoder frames and references. Every period: the same
subset, consensus, allocation status, iterations and detail, results of the same types,
and twist, slip, torques (and pose, wrench, feedforward, ...) within 1e-9. Then the
20,000 recorded frames run through both backends as one stream with mode switches
(other gains and allocator settings among them) and resets in between.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from allocator import AllocatorConfig, Controller, Gains, QpWeights

from .helpers import ROOT, PeriodComparison
from .test_closed_loop_kernels import _experiment_api

FRAMES_PER_MODE = 5000
MODES = ("naive", "pd", "pinv", "qp")
TOL = 1e-9


@pytest.fixture(scope="module")
def experiment():
    load_experiment, _ = _experiment_api()
    loaded = load_experiment(ROOT / "configs" / "paper.toml")
    # run_mode's Controller is the numpy reference (the default backend is the compiled one)
    return dataclasses.replace(
        loaded,
        duration=FRAMES_PER_MODE * loaded.plant_config.control_period,
        settings=dataclasses.replace(loaded.settings, backend="numpy"),
    )


def _controller(experiment, mode, backend):
    return Controller.from_settings(
        experiment.vehicle,
        mode,
        experiment.settings,
        pose=experiment.trajectory.start_pose,
        backend=backend,
    )


@pytest.fixture(scope="module")
def closed_loop(experiment):
    """Per mode: the comparison of the two backends along the numpy closed loop, and
    the frames (q, qdot, reference) it recorded."""
    _, run_mode = _experiment_api()
    period = experiment.plant_config.control_period
    runs = {"slipping": dict.fromkeys(MODES, 0)}
    for mode in MODES:
        compiled = _controller(experiment, mode, "compiled")
        comparison, frames = PeriodComparison(), []

        def on_step(
            k,
            frame,
            out,
            next_frame,
            truth,
            compiled=compiled,
            comparison=comparison,
            frames=frames,
            mode=mode,
        ):
            reference = experiment.trajectory.reference(k * period)
            mine = compiled.step(frame.positions, frame.rates, period, reference)
            comparison.add(out, mine)
            frames.append((frame.positions.copy(), frame.rates.copy(), reference))
            runs["slipping"][mode] += bool(np.abs(out.estimate.slip).max() > 0.05)

        run_mode(experiment, mode, on_step=on_step)
        runs[mode] = comparison, frames
    return runs


@pytest.mark.parametrize("mode", MODES)
def test_compiled_controller_reproduces_the_numpy_closed_loop(closed_loop, mode):
    comparison, frames = closed_loop[mode]
    slipping = closed_loop["slipping"]
    print(mode, comparison.statuses, {k: f"{v:.1e}" for k, v in comparison.worst.items()})
    assert comparison.periods == len(frames) == FRAMES_PER_MODE
    comparison.check(TOL)
    assert slipping[mode] > 100  # wheel 1 slips in this scenario


def test_the_friction_estimate_in_the_pyramids_agrees(experiment):
    """The qp mode with ``[controller.friction] use_in_qp``: the compiled period computes
    the same friction estimate (and so the same pyramids and torques) on the numpy
    closed loop's frames, and wheel 1 is counted as slipping in part of them."""
    _, run_mode = _experiment_api()
    friction = dataclasses.replace(experiment.settings.friction, use_in_qp=True)
    with_estimate = dataclasses.replace(
        experiment, settings=dataclasses.replace(experiment.settings, friction=friction)
    )
    compiled = _controller(with_estimate, "qp", "compiled")
    period = experiment.plant_config.control_period
    comparison, slipping = PeriodComparison(), [0]

    def on_step(k, frame, out, next_frame, truth):
        reference = experiment.trajectory.reference(k * period)
        comparison.add(out, compiled.step(frame.positions, frame.rates, period, reference))
        slipping[0] += bool(out.friction.slipping[0])

    run_mode(with_estimate, "qp", on_step=on_step)
    print({k: f"{v:.1e}" for k, v in comparison.worst.items() if k.startswith("friction")})
    comparison.check(TOL)
    assert slipping[0] > 50


@pytest.mark.parametrize("mode", ["pinv", "qp"])
def test_the_distrust_of_a_wheel_agrees(experiment, mode):
    """``[controller.friction] distrust_below`` (eq. N8): on the numpy closed loop's
    frames the compiled period distrusts the same wheel in the same periods and so
    chooses the same subsets; wheel 1 (on ice) is distrusted in part of the run and
    then out of the estimator's subset (but where the other wheels do not agree among
    themselves, as for a held wheel), and no other wheel ever is distrusted."""
    _, run_mode = _experiment_api()
    friction = dataclasses.replace(experiment.settings.friction, distrust_below=0.25)
    distrusting = dataclasses.replace(
        experiment, settings=dataclasses.replace(experiment.settings, friction=friction)
    )
    compiled = _controller(distrusting, mode, "compiled")
    period = experiment.plant_config.control_period
    comparison = PeriodComparison()
    distrusted = np.zeros(4, dtype=int)
    wheel_1_used = [0]
    previous = [np.zeros(4, dtype=bool)]

    def on_step(k, frame, out, next_frame, truth):
        reference = experiment.trajectory.reference(k * period)
        comparison.add(out, compiled.step(frame.positions, frame.rates, period, reference))
        distrusted[:] += out.friction.distrusted
        # distrusted in the last period: this frame's subset leaves wheel 1 out
        wheel_1_used[0] += bool(previous[0][0] and out.estimate.subset[:2].any())
        previous[0] = out.friction.distrusted.copy()

    run_mode(distrusting, mode, on_step=on_step)
    comparison.check(TOL)
    print(mode, distrusted, wheel_1_used)
    assert distrusted[0] > FRAMES_PER_MODE // 10
    assert distrusted[1:].sum() == 0
    assert wheel_1_used[0] <= distrusted[0] // 100


#: (frame, action) of the stream test: switches with other settings, and resets
def _schedule(experiment):
    settings = experiment.settings
    soft = AllocatorConfig(null_space_gain=(2.0, 0.2))
    remembering = dataclasses.replace(settings.allocator, weights=QpWeights(slip_memory=0.99))
    stiff = Gains(kp=(9.0, 9.0, 6.0), kd=(6.0, 6.0, 5.0))
    return {
        700: ("switch", ("pinv", stiff, soft, "daqp")),
        1900: ("switch", ("naive", None, None, "daqp")),
        2600: ("restart", None),  # as the node after a silence: estimator pose kept, naive pose too
        3300: ("switch", ("qp", stiff, remembering, "daqp")),
        5000: ("reset", None),  # the next run's frames: back to the start pose
        5800: ("switch", ("pd", None, settings.allocator, "daqp")),
        7200: ("settings", "qp"),
        10000: ("reset", None),
        10100: ("switch", ("pinv", None, settings.allocator, "daqp")),
        12500: (
            "switch",
            ("qp", Gains(), AllocatorConfig(weights=QpWeights(tracking=None)), "daqp"),
        ),
        15000: ("reset", None),
        15001: ("settings", "naive"),
        16500: ("settings", "qp"),
        18800: (
            "switch",
            ("qp", None, AllocatorConfig(weights=QpWeights(friction_faces=4)), "daqp"),
        ),
    }


def _apply(controller, action, argument, experiment):
    if action == "switch":
        controller.switch(*argument)
    elif action == "settings":
        controller.switch_settings(argument, experiment.settings)
    elif action == "reset":
        controller.reset(experiment.trajectory.start_pose)
    else:  # restart
        naive_pose = controller.naive_pose.copy()
        controller.reset(controller.estimator.pose.copy())
        controller.naive_pose = naive_pose


def test_switches_and_resets_mid_stream_agree(closed_loop, experiment):
    frames = [frame for mode in MODES for frame in closed_loop[mode][1]]
    assert len(frames) == 4 * FRAMES_PER_MODE
    period = experiment.plant_config.control_period
    reference, compiled = (
        _controller(experiment, "qp", "numpy"),
        _controller(experiment, "qp", "compiled"),
    )
    schedule = _schedule(experiment)
    comparison, modes_seen, pose_gap = PeriodComparison(), set(), 0.0
    for k, (q, qdot, ref) in enumerate(frames):
        if k in schedule:
            for controller in (reference, compiled):
                _apply(controller, *schedule[k], experiment)
            assert compiled.mode == reference.mode
            pose_gap = max(
                pose_gap,
                float(np.abs(compiled.estimator.pose - reference.estimator.pose).max()),
                float(np.abs(compiled.naive_pose - reference.naive_pose).max()),
            )
        comparison.add(reference.step(q, qdot, period, ref), compiled.step(q, qdot, period, ref))
        modes_seen.add(reference.mode)
    print(comparison.statuses, {k: f"{v:.1e}" for k, v in comparison.worst.items()})
    assert modes_seen == set(MODES)
    assert pose_gap <= TOL
    comparison.check(TOL)


@pytest.mark.parametrize("mode", ["pinv", "qp"])
def test_coarse_encoders_feed_the_window_rates_to_the_friction_feedforward(mode):
    """paper-4096 (coarse encoders: the window is set to 35 ms, ``smooth_rates`` resolves
    to the window's rates, docs/estimator.md eq. N7), 3 s of the numpy closed loop: the
    compiled controller stepped on the same frames gives the same periods (feedforward,
    torques, ... within 1e-9), and its feedforward is not the one of the frame's rates."""
    load_experiment, run_mode = _experiment_api()
    loaded = load_experiment(ROOT / "configs" / "scenarios" / "paper-4096.toml")
    experiment = dataclasses.replace(
        loaded,
        duration=3.0,
        settings=dataclasses.replace(loaded.settings, backend="numpy"),
    )
    frame_rates = dataclasses.replace(
        experiment,
        settings=dataclasses.replace(
            experiment.settings,
            estimator=dataclasses.replace(experiment.settings.estimator, smooth_rates=False),
        ),
    )
    compiled = _controller(experiment, mode, "compiled")
    unsmoothed = _controller(frame_rates, mode, "compiled")
    assert compiled.estimator.core.smooth_rates and not unsmoothed.estimator.core.smooth_rates
    period = experiment.plant_config.control_period
    comparison, differs = PeriodComparison(), [0]

    def on_step(k, frame, out, next_frame, truth):
        reference = experiment.trajectory.reference(k * period)
        comparison.add(out, compiled.step(frame.positions, frame.rates, period, reference))
        other = unsmoothed.step(frame.positions, frame.rates, period, reference)
        differs[0] += bool(np.abs(other.control.feedforward - out.control.feedforward).max() > 1e-3)

    run_mode(experiment, mode, on_step=on_step)
    comparison.check(TOL)
    assert differs[0] > 300, differs[0]
