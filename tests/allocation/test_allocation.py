"""The allocation family: pseudo-inverse (eq. 19, 24, 25) and the slip-weighted QP."""

import numpy as np
import pytest

from allocator import (
    Allocator,
    AllocatorConfig,
    InputError,
    QpWeights,
    UnknownModeError,
    UnknownSolverError,
    available_backends,
)
from allocator.allocation import PAPER_LAW, AllocationQp
from allocator.allocation.pinv import min_norm_torques, null_space_term

PLAIN = QpWeights(
    tracking=None, effort=1.0, slip=0.0, smoothing=0.0, friction_faces=0, torque_limits=False
)
# backends that solve this small dense QP to high accuracy from qpsolvers
EXACT = [name for name in ("quadprog", "daqp") if name in available_backends()]


def random_request(rng, scale=1.0):
    steer = rng.uniform(-np.pi, np.pi, 4)
    wrench = rng.normal(size=3) * np.array([150.0, 150.0, 30.0]) * scale
    slip = rng.normal(size=8) * 0.3 * (rng.uniform(size=8) < 0.3)
    return wrench, steer, slip


# -- pseudo-inverse ----------------------------------------------------------------


def test_pinv_delivers_the_wrench(vehicle, rng):
    alloc = Allocator(vehicle, mode="pinv", config=AllocatorConfig(null_space_gain=(0.0, 0.0)))
    for _ in range(200):
        wrench, steer, _ = random_request(rng, 0.1)
        result = alloc.allocate(wrench, steer)
        assert result.status == "ok"
        np.testing.assert_allclose(vehicle.jacobian(steer).T @ result.torques, wrench, atol=1e-9)
        assert result.residual < 1e-9


def test_null_space_term_keeps_the_wrench(vehicle, rng):
    for _ in range(200):
        steer = rng.uniform(-np.pi, np.pi, 4)
        jac = vehicle.jacobian(steer)
        term = null_space_term(jac, rng.normal(size=8), rng.uniform(0, 5, 8))
        np.testing.assert_allclose(jac.T @ term, 0.0, atol=1e-9)
        assert np.linalg.norm(term) > 0


def test_null_space_term_lowers_a_slipping_wheels_torque(vehicle, rng):
    """The wheel's roll joint slips in the direction of its torque (a wheel spun up by
    its motor): its torque magnitude goes down, the wrench is unchanged."""
    alloc = Allocator(vehicle, mode="pinv", config=AllocatorConfig(null_space_gain=(1.0, 0.1)))
    lowered = 0
    for _ in range(200):
        wrench, steer, _ = random_request(rng, 0.1)
        plain = min_norm_torques(vehicle.jacobian(steer), wrench)
        wheel = rng.integers(4)
        slip = rng.normal(size=8) * 1e-3  # estimated slip is never exactly zero
        slip[2 * wheel] = 0.5 * np.sign(plain[2 * wheel])
        result = alloc.allocate(wrench, steer, slip)
        np.testing.assert_allclose(vehicle.jacobian(steer).T @ result.torques, wrench, atol=1e-9)
        lowered += abs(result.torques[2 * wheel]) < abs(plain[2 * wheel])
        assert result.torques[2 * wheel] * plain[2 * wheel] >= -1e-12  # reduced, never reversed
    assert lowered == 200


def test_pinv_saturates_uniformly(vehicle):
    alloc = Allocator(vehicle, mode="pinv")
    steer = np.zeros(4)
    result = alloc.allocate([5000.0, 0.0, 0.0], steer)
    assert result.status == "saturated"
    assert np.max(np.abs(result.torques) / vehicle.torque_max) == pytest.approx(1.0)
    delivered = vehicle.jacobian(steer).T @ result.torques
    assert delivered[0] > 0 and abs(delivered[1]) < 1e-9  # direction kept


# -- QP ------------------------------------------------------------------------------


@pytest.mark.parametrize("solver", available_backends())
def test_plain_qp_equals_min_norm_pinv(vehicle, rng, solver):
    """Identity weights, hard equality, no inequalities: the QP is the pseudo-inverse."""
    alloc = Allocator(vehicle, mode="qp", solver=solver, config=AllocatorConfig(weights=PLAIN))
    for _ in range(20):
        wrench, steer, _ = random_request(rng, 0.2)
        result = alloc.allocate(wrench, steer)
        assert result.status == "optimal", result.detail
        np.testing.assert_allclose(
            result.torques, min_norm_torques(vehicle.jacobian(steer), wrench), atol=1e-6
        )


#: [N m] how close each backend's paper-law QP comes to the closed form, 1e-9 unless
#: listed; measured worst over 200 requests: daqp, quadprog 3e-15; osqp (eps 1e-9, no
#: polishing) 6e-10, bounded with a margin
PAPER_LAW_TOL = {"osqp": 1e-8}


def paper_law_requests(vehicle, rng, count):
    """(wrench, steer, slip, closed form) with the closed form within the motor limits."""
    gain = np.tile([1.0, 0.1], 4)  # AllocatorConfig's null_space_gain
    while count:
        wrench, steer, _ = random_request(rng, 0.2)
        slip = rng.normal(size=8) * rng.choice([0.05, 0.5, 3.0])
        jac = vehicle.jacobian(steer)
        law = min_norm_torques(jac, wrench) + null_space_term(jac, slip, gain)
        if np.all(np.abs(law) < vehicle.torque_max):
            count -= 1
            yield wrench, steer, slip, law


@pytest.mark.parametrize("solver", available_backends())
def test_paper_law_is_an_exact_mode_of_the_qp(vehicle, rng, solver):
    """Hard equality, the null-space reference alone, no inequalities (PAPER_LAW): the QP's
    answer is the paper's law (C^T)^+ F + N K_1 S (eq. 19, 24, 25), slip of every size."""
    alloc = Allocator(vehicle, mode="qp", solver=solver, config=AllocatorConfig(weights=PAPER_LAW))
    tolerance = PAPER_LAW_TOL.get(solver, 1e-9)
    worst = 0.0
    for wrench, steer, slip, law in paper_law_requests(vehicle, rng, 50):
        result = alloc.allocate(wrench, steer, slip)
        assert result.status == "optimal", result.detail
        worst = max(worst, float(np.abs(result.torques - law).max()))
    assert worst <= tolerance, (solver, worst)


def test_paper_law_follows_the_null_space_gain(vehicle, rng):
    """K_1 is the allocator's null_space_gain; (0, 0) leaves the pseudo-inverse."""
    gain = (2.0, 0.3)
    config = AllocatorConfig(null_space_gain=gain, weights=PAPER_LAW)
    alloc = Allocator(vehicle, "qp", config=config)
    no_gain = AllocatorConfig(null_space_gain=(0.0, 0.0), weights=PAPER_LAW)
    plain = Allocator(vehicle, "qp", config=no_gain)
    for _ in range(20):
        wrench, steer, _ = random_request(rng, 0.1)
        slip = rng.normal(size=8) * 0.2
        jac = vehicle.jacobian(steer)
        law = min_norm_torques(jac, wrench) + null_space_term(jac, slip, np.tile(gain, 4))
        np.testing.assert_allclose(alloc.allocate(wrench, steer, slip).torques, law, atol=1e-9)
        np.testing.assert_allclose(
            plain.allocate(wrench, steer, slip).torques, min_norm_torques(jac, wrench), atol=1e-9
        )


def test_null_space_reference_off_leaves_the_qp_unchanged(vehicle, rng):
    """The default weight 0 builds the same QP bit for bit (pcv compare stays identical)."""
    off = AllocationQp(vehicle, QpWeights(null_space_reference=0.0), None, (3.0, 1.0))
    default = AllocationQp(vehicle, QpWeights())
    for _ in range(20):
        wrench, steer, slip = random_request(rng)
        jac, previous = vehicle.jacobian(steer), rng.normal(size=8)
        loads = vehicle.normal_load_static
        for mine, theirs in zip(
            off.build(jac, wrench, slip, loads, previous),
            default.build(jac, wrench, slip, loads, previous),
            strict=True,
        ):
            np.testing.assert_array_equal(mine, theirs)


def test_null_space_reference_pulls_a_slipping_joint_against_its_slip(vehicle, rng):
    """Without inequalities the reference pulls a slipping joint's torque toward K_1 S,
    against its slip (the change is a PSD projection of the pull), the wrench tracked."""
    weights = QpWeights(null_space_reference=1.0, friction_faces=0, torque_limits=False)
    with_reference = Allocator(vehicle, "qp", config=AllocatorConfig(weights=weights))
    # the same cost without K_1 S (its quadratic part): the pull alone differs
    without = Allocator(
        vehicle, "qp", config=AllocatorConfig(null_space_gain=(0.0, 0.0), weights=weights)
    )
    lowered = 0
    for _ in range(100):
        wrench, steer, _ = random_request(rng, 0.2)
        with_reference.reset(), without.reset()
        plain = min_norm_torques(vehicle.jacobian(steer), wrench)
        joint = 2 * rng.integers(4)
        slip = np.zeros(8)
        slip[joint] = 0.3 * np.sign(plain[joint])
        ours = with_reference.allocate(wrench, steer, slip)
        theirs = without.allocate(wrench, steer, slip)
        assert ours.residual < 1e-2 * np.linalg.norm(wrench)
        lowered += (ours.torques[joint] - theirs.torques[joint]) * slip[joint] < 0.0
    assert lowered == 100


def test_effort_may_be_zero_only_with_the_reference():
    QpWeights(effort=0.0, null_space_reference=1.0)
    with pytest.raises(InputError, match="effort"):
        QpWeights(effort=0.0)
    with pytest.raises(InputError, match="null_space_reference"):
        QpWeights(null_space_reference=-1.0)
    with pytest.raises(InputError, match="null_space_reference"):
        QpWeights(null_space_reference=1e7)


def test_qp_constraints_hold_and_match_an_exact_solver(vehicle, rng):
    """1000 random instances, many with active cones or limits: daqp's answer satisfies
    the pyramids and torque limits to 1e-6 and agrees with quadprog."""
    assert "quadprog" in available_backends()
    stateless = AllocatorConfig(weights=QpWeights(slip_memory=0.0))  # each build independent
    daqp = Allocator(vehicle, mode="qp", solver="daqp", config=stateless)
    reference = Allocator(vehicle, mode="qp", solver="quadprog", config=stateless)
    builder = AllocationQp(vehicle, stateless.weights)
    active = 0
    for _ in range(1000):
        wrench, steer, slip = random_request(rng, scale=rng.choice([0.3, 1.0, 4.0]))
        loads = vehicle.normal_load_static * rng.uniform(0.5, 1.5, 4)
        previous = rng.normal(size=8)
        daqp.torque_prev = previous.copy()
        reference.torque_prev = previous.copy()
        ours = daqp.allocate(wrench, steer, slip, loads)
        theirs = reference.allocate(wrench, steer, slip, loads)
        assert ours.status == theirs.status == "optimal"
        problem = builder.build(vehicle.jacobian(steer), wrench, slip, loads, previous)
        assert problem.violation(ours.torques) <= 1e-6
        assert np.all(np.abs(ours.torques) <= vehicle.torque_max + 1e-9)
        gap = problem.objective(ours.torques) - problem.objective(theirs.torques)
        assert abs(gap) <= 1e-6 * max(1.0, abs(problem.objective(theirs.torques)))
        np.testing.assert_allclose(ours.torques, theirs.torques, atol=1e-5)
        active += bool(
            np.max(problem.G @ ours.torques - problem.h) > -1e-6
            or np.max(np.abs(ours.torques) - vehicle.torque_max) > -1e-6
        )
    assert active >= 200  # the test exercises the inequalities, not just the cost


def test_osqp_agrees_with_daqp(vehicle, rng):
    osqp = Allocator(vehicle, mode="qp", solver="osqp")
    daqp = Allocator(vehicle, mode="qp", solver="daqp")
    for _ in range(50):
        wrench, steer, slip = random_request(rng)
        ours, theirs = osqp.allocate(wrench, steer, slip), daqp.allocate(wrench, steer, slip)
        osqp.torque_prev = daqp.torque_prev = theirs.torques
        assert ours.status == "optimal"
        np.testing.assert_allclose(ours.torques, theirs.torques, atol=1e-2)


def test_slip_weighting_moves_torque_off_a_slipping_wheel(vehicle, rng):
    alloc = Allocator(vehicle, mode="qp")
    for _ in range(100):
        wrench, steer, _ = random_request(rng, 0.2)
        wheel = rng.integers(4)
        alloc.reset()
        calm = alloc.allocate(wrench, steer)
        slip = np.zeros(8)
        slip[2 * wheel : 2 * wheel + 2] = [0.8, 0.4]
        alloc.reset()
        slipping = alloc.allocate(wrench, steer, slip)
        share = np.linalg.norm(slipping.torques[2 * wheel : 2 * wheel + 2])
        assert share < np.linalg.norm(calm.torques[2 * wheel : 2 * wheel + 2])
        assert slipping.residual < 1e-2 * np.linalg.norm(wrench)  # others take over


def test_reset_forgets_torques_and_slip(vehicle, rng):
    used, fresh = Allocator(vehicle, "qp"), Allocator(vehicle, "qp")
    for _ in range(20):
        used.allocate(*random_request(rng))
    used.reset()
    wrench, steer, _ = random_request(rng)
    np.testing.assert_array_equal(
        used.allocate(wrench, steer).torques, fresh.allocate(wrench, steer).torques
    )


def test_slip_memory_keeps_a_wheel_unloaded_then_decays(vehicle):
    wrench, steer = np.array([60.0, 20.0, 4.0]), np.array([0.2, -0.1, 0.3, 0.0])
    slip = np.zeros(8)
    slip[0:2] = [1.0, 0.5]
    remembering = Allocator(
        vehicle, "qp", config=AllocatorConfig(weights=QpWeights(slip_memory=0.99))
    )
    forgetting = Allocator(
        vehicle, "qp", config=AllocatorConfig(weights=QpWeights(slip_memory=0.0))
    )
    for alloc in (remembering, forgetting):
        alloc.allocate(wrench, steer, slip)
    share = lambda r: np.linalg.norm(r.torques[:2])  # noqa: E731
    calm = np.zeros(8)
    # the slip is gone from the estimate: without memory the wheel is loaded again at once
    assert share(remembering.allocate(wrench, steer, calm)) < 0.8 * share(
        forgetting.allocate(wrench, steer, calm)
    )
    for _ in range(2000):  # 0.99 ** 2000: the memory has decayed
        late = remembering.allocate(wrench, steer, calm)
    np.testing.assert_allclose(
        late.torques, forgetting.allocate(wrench, steer, calm).torques, atol=1e-3
    )


def test_infeasible_request_falls_back(vehicle):
    hard = AllocatorConfig(weights=QpWeights(tracking=None))
    alloc = Allocator(vehicle, mode="qp", config=hard)
    result = alloc.allocate([20000.0, 0.0, 0.0], np.zeros(4))
    assert result.status == "fallback_infeasible"
    assert result.fallback and result.detail
    assert np.all(np.isfinite(result.torques))
    assert np.all(np.abs(result.torques) <= vehicle.torque_max + 1e-12)
    delivered = vehicle.jacobian(np.zeros(4)).T @ result.torques
    assert delivered[0] > 0  # pushes the right way, within limits


def test_time_budget_overrun_falls_back(vehicle):
    alloc = Allocator(vehicle, mode="qp", config=AllocatorConfig(time_budget=0.0))
    result = alloc.allocate([50.0, 0.0, 0.0], np.zeros(4))
    assert result.status == "fallback_overrun"
    np.testing.assert_allclose(
        result.torques, min_norm_torques(vehicle.jacobian(np.zeros(4)), np.array([50.0, 0.0, 0.0]))
    )


def test_result_telemetry(vehicle):
    result = Allocator(vehicle, mode="qp", solver="daqp").allocate([30.0, 10.0, 2.0], np.zeros(4))
    assert (result.mode, result.backend, result.status) == ("qp", "daqp", "optimal")
    assert result.iterations >= 0 and result.solve_time > 0
    assert result.violation <= 1e-9 and result.residual < 1e-2
    assert result.torques.shape == (8,)


def test_bad_input_raises_typed_errors(vehicle):
    alloc = Allocator(vehicle, mode="qp")
    with pytest.raises(InputError, match=r"wrench: must have shape \(3,\)"):
        alloc.allocate(np.zeros(4), np.zeros(4))
    with pytest.raises(InputError, match="steer: must be finite"):
        alloc.allocate(np.zeros(3), [0, np.nan, 0, 0])
    with pytest.raises(InputError, match="slip"):
        alloc.allocate(np.zeros(3), np.zeros(4), slip=np.zeros(4))
    with pytest.raises(InputError, match="normal_load"):
        alloc.allocate(np.zeros(3), np.zeros(4), normal_load=[-1.0, 1, 1, 1])
    with pytest.raises(UnknownModeError, match="'lqr'"):
        Allocator(vehicle, mode="lqr")
    with pytest.raises(UnknownSolverError, match="'nosuchsolver'.*available: .*daqp"):
        Allocator(vehicle, mode="qp", solver="nosuchsolver")
    with pytest.raises(InputError, match="friction_faces"):
        QpWeights(friction_faces=5)
