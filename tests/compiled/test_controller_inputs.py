"""Both controller backends reject the same bad inputs with the same typed errors and
messages (tests/helpers/bad_inputs.py's Controller.step cases and the constructor's), accept
the same convertible ones with the same result, and are chosen the same ways
(argument, ``[controller] backend``, ``from_settings``)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from allocator import AllocatorConfig, Controller, Reference
from allocator.config import Table
from allocator.control.backend import CONTROLLER_BACKENDS, DEFAULT_BACKEND
from allocator.control.settings import ControllerSettings, controller_settings_from_table
from allocator.errors import ConfigError, InputError, PcvError, UnknownModeError, UnknownSolverError
from tests.helpers import bad_inputs

from .helpers import paper_vehicle

STEP_CASES = [c for c in bad_inputs.CASES if getattr(c.call, "steps_a_controller", False)]
REST = Reference(np.zeros(3), np.zeros(3), np.zeros(3))


@pytest.fixture(scope="module")
def vehicle():
    return paper_vehicle()


def _raised(call):
    with pytest.raises(PcvError) as caught:
        call()
    return type(caught.value), str(caught.value), getattr(caught.value, "argument", None)


def test_the_step_cases_are_found():
    assert len(STEP_CASES) >= 20


@pytest.mark.filterwarnings("ignore::RuntimeWarning")
@pytest.mark.parametrize("case", STEP_CASES, ids=[c.label for c in STEP_CASES])
def test_bad_frames_raise_the_same_typed_errors_on_both_backends(case):
    raised = {backend: _raised(lambda b=backend: case.call(b)) for backend in CONTROLLER_BACKENDS}
    assert raised["compiled"] == raised["numpy"]
    error, message, _ = raised["compiled"]
    assert issubclass(error, case.error) and case.names in message, message


CONSTRUCTION = {
    "mode 'mpc'": (lambda v, b: Controller(v, "mpc", backend=b), UnknownModeError),
    "solver 'cplex'": (
        lambda v, b: Controller(v, "qp", solver="cplex", backend=b),
        UnknownSolverError,
    ),
    "daqp setting": (
        lambda v, b: Controller(
            v, "qp", allocator=AllocatorConfig(solver_settings={"tol": 1}), backend=b
        ),
        InputError,
    ),
    "pose (2,)": (lambda v, b: Controller(v, "qp", pose=(0.0, 0.0), backend=b), InputError),
    "pose nan": (
        lambda v, b: Controller(v, "qp", pose=(0.0, math.nan, 0.0), backend=b),
        InputError,
    ),
    "switch 'QP'": (lambda v, b: Controller(v, "pinv", backend=b).switch("QP"), UnknownModeError),
    "switch solver": (
        lambda v, b: Controller(v, "pinv", backend=b).switch("qp", solver="nope"),
        UnknownSolverError,
    ),
    "reset pose inf": (
        lambda v, b: Controller(v, "pd", backend=b).reset((math.inf, 0.0, 0.0)),
        InputError,
    ),
    "reset pose 'x'": (lambda v, b: Controller(v, "pd", backend=b).reset("x"), InputError),
}


@pytest.mark.parametrize("name", CONSTRUCTION)
def test_bad_settings_raise_the_same_errors_on_both_backends(vehicle, name):
    build, error = CONSTRUCTION[name]
    raised = {
        backend: _raised(lambda b=backend: build(vehicle, b)) for backend in CONTROLLER_BACKENDS
    }
    assert raised["compiled"] == raised["numpy"]
    assert raised["compiled"][0] is error


def test_an_unknown_backend_is_named(vehicle):
    for bad in ("cuda", None, ["compiled"]):
        with pytest.raises(
            InputError,
            match=r"^backend: unknown controller backend .*choose one of numpy, "
            r"compiled",
        ) as caught:
            Controller(vehicle, "qp", backend=bad)
        assert caught.value.argument == "backend"


@pytest.mark.parametrize("backend", CONTROLLER_BACKENDS)
def test_a_rejected_frame_or_switch_leaves_the_controller_as_it_was(vehicle, backend):
    controller, twin = (
        Controller(vehicle, "qp", backend=backend),
        Controller(vehicle, "qp", backend=backend),
    )
    good = (np.zeros(8), np.full(8, 0.1), 1e-3, REST)
    controller.step(*good), twin.step(*good)
    for bad in (
        (np.zeros(8), np.full(8, math.nan), 1e-3, REST),
        (np.zeros(8), np.full(8, 0.1), -1.0, REST),
        (np.zeros(8), np.full(8, 0.1), 1e-3, (np.zeros(3), np.full(3, math.inf), np.zeros(3))),
    ):
        with pytest.raises(InputError):
            controller.step(*bad)
    with pytest.raises(UnknownSolverError):
        controller.switch("qp", solver="nope")
    assert controller.mode == "qp"
    for _ in range(3):
        np.testing.assert_array_equal(controller.step(*good).torques, twin.step(*good).torques)
    np.testing.assert_array_equal(controller.estimator.pose, twin.estimator.pose)


# accepted by the Python checks after a conversion (the compiled fast path declines)
CONVERTIBLE = {
    "lists": lambda q, qdot, dt, r: (q.tolist(), qdot.tolist(), dt, tuple(a.tolist() for a in r)),
    "float32": lambda q, qdot, dt, r: (q.astype(np.float32), qdot.astype(np.float32), dt, r),
    "strided": lambda q, qdot, dt, r: (np.repeat(q, 2)[::2], np.repeat(qdot, 2)[::2], dt, r),
    "int dt and a plain tuple": lambda q, qdot, dt, r: (q, qdot, 1, tuple(r)),
    "numpy dt": lambda q, qdot, dt, r: (q, qdot, np.float64(dt), r),
    "read-only": lambda q, qdot, dt, r: (_readonly(q), _readonly(qdot), dt, r),
}


def _readonly(array):
    array = array.copy()
    array.flags.writeable = False
    return array


@pytest.mark.parametrize("name", CONVERTIBLE)
def test_convertible_inputs_give_the_same_periods(vehicle, name):
    q = np.linspace(-0.4, 0.4, 8)
    qdot = np.linspace(-0.5, 0.6, 8)
    reference = Reference(np.array([0.01, 0.0, 0.02]), np.array([0.2, 0.0, 0.1]), np.zeros(3))
    plain, converted = (Controller(vehicle, "qp", backend=b) for b in ("numpy", "compiled"))
    for k in range(5):
        frame = (q + 0.001 * k, qdot, 1e-3, reference)
        ours = plain.step(*CONVERTIBLE[name](*frame))
        theirs = converted.step(*CONVERTIBLE[name](*frame))
        np.testing.assert_allclose(theirs.torques, ours.torques, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(theirs.estimate.subset, ours.estimate.subset)


def test_the_config_key_chooses_the_backend(vehicle):
    def settings(**data):
        return controller_settings_from_table(Table(data, "exp.toml", "controller."))

    assert settings().backend == DEFAULT_BACKEND == ControllerSettings().backend
    assert settings(backend="compiled").backend == "compiled"
    assert settings(backend="numpy").backend == "numpy"
    for bad in ("cuda", 3, "Compiled"):
        with pytest.raises(ConfigError) as caught:
            settings(backend=bad)
        assert (caught.value.path, caught.value.key, caught.value.value) == (
            "exp.toml",
            "controller.backend",
            bad,
        )
        assert repr(bad) in str(caught.value)
    compiled = settings(backend="compiled")
    assert Controller.from_settings(vehicle, "qp", compiled).backend == "compiled"
    assert Controller.from_settings(vehicle, "qp", compiled, backend="numpy").backend == "numpy"
    assert Controller.from_settings(vehicle, "pd", settings()).backend == DEFAULT_BACKEND
    assert Controller(vehicle).backend == DEFAULT_BACKEND


def test_an_experiment_file_chooses_the_backend(tmp_path):
    from pcv_sim.experiment import load_experiment

    text = bad_inputs.EXPERIMENT_TEXT.replace(
        'solver = "daqp"', 'solver = "daqp"\nbackend = "compiled"', 1
    )
    path = tmp_path / "exp.toml"
    path.write_text(text)
    assert load_experiment(path).settings.backend == "compiled"


def test_the_fast_path_takes_only_what_the_python_checks_pass_unchanged(vehicle):
    """_core.Period.step declines (None, nothing changed) whatever the Python checks would
    convert or reject; then Controller.step runs them."""
    from allocator.control.period import MAX_JOINT_RATE
    from allocator.validation import MAX_PERIOD, MIN_PERIOD

    controller = Controller(vehicle, "qp", backend="compiled")
    period, naive_pose = controller._compiled.core, controller.naive_pose

    def takes(*args):
        return period.step(*args, naive_pose) is not None

    q, qdot = np.zeros(8), np.full(8, 0.1)
    assert takes(q, qdot, 1e-3, REST)
    assert takes(q, np.full(8, MAX_JOINT_RATE), MIN_PERIOD, (np.zeros(3),) * 3)
    frames, pose, naive = (
        controller.estimator.core.frames,
        controller.estimator.pose,
        naive_pose.copy(),
    )
    declined = [
        (q.tolist(), qdot, 1e-3, REST),
        (q, qdot.astype(np.float32), 1e-3, REST),
        (q, qdot.astype(">f8"), 1e-3, REST),
        (np.zeros(16)[::2], qdot, 1e-3, REST),
        (q, np.full(8, 1.0001e4), 1e-3, REST),
        (np.full(8, math.inf), qdot, 1e-3, REST),
        (q, np.full(8, math.nan), 1e-3, REST),
        (q, qdot, 1, REST),
        (q, qdot, True, REST),
        (q, qdot, 0.0, REST),
        (q, qdot, 2 * MAX_PERIOD, REST),
        (q, qdot, math.nan, REST),
        (q, qdot, 1e-3, None),
        (q, qdot, 1e-3, REST[:2]),
        (q, qdot, 1e-3, list(REST)),
        (q, qdot, 1e-3, Reference(np.zeros(3), np.zeros(3), np.full(3, math.nan))),
        (q, qdot, 1e-3, Reference(np.zeros(3), np.zeros(4), np.zeros(3))),
        (q, qdot, 1e-3, Reference(np.zeros(3), np.zeros((3, 1)), np.zeros(3))),
        (np.zeros(8).view(np.recarray), qdot, 1e-3, REST),
        (None, qdot, 1e-3, REST),
    ]
    assert [takes(*args) for args in declined] == [False] * len(declined)
    assert controller.estimator.core.frames == frames
    np.testing.assert_array_equal(controller.estimator.pose, pose)
    np.testing.assert_array_equal(naive_pose, naive)
    with pytest.raises(TypeError, match="^naive_pose: must be a writeable"):
        period.step(q, qdot, 1e-3, REST, naive_pose.astype(np.float32))
