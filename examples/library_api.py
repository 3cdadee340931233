"""The library API on your own encoder frames: the slip estimator and the allocator,
no plant, no network (``pip install pcv-allocator``, the core only).

    python examples/library_api.py

A vehicle drives straight at 0.2 m/s with its casters aligned; wheel 1 (joint
``roll_1``) spins 30 % faster than it rolls, as on ice. The estimator finds the
body twist from the other joints and wheel 1's slip ratio; both allocation modes
then give that wheel less rolling torque than the others (pinv by its slip-driven
null-space term, eq. 25; qp by its slip-weighted cost), delivering the same force.
"""

from pathlib import Path

import numpy as np

from allocator import Allocator, SlipEstimator, load_vehicle

VEHICLE = Path(__file__).resolve().parents[1] / "configs" / "vehicles" / "paper-4pcv.toml"

vehicle = load_vehicle(VEHICLE)
steer = np.zeros(4)  # [rad] the 4 steering angles: casters aligned with the body x axis
twist = np.array([0.2, 0.0, 0.0])  # [m/s, m/s, rad/s] body frame: straight ahead
C = vehicle.jacobian(steer)  # (8, 3), eq. (13): joint rates qdot = C twist

dt = 0.001  # [s] the control period
estimator = SlipEstimator(vehicle)
q = np.zeros(8)  # joint positions [rad]: roll_1, steer_1, ..., roll_4, steer_4
for _ in range(200):  # 0.2 s of frames: your encoders' readings go here
    qdot = C @ twist
    qdot[0] *= 1.3  # wheel 1 slips: its encoder reads 30 % more than the motion
    q = q + qdot * dt
    q[1::2] = steer  # the steering joints hold their angles
    estimate = estimator.update(q, qdot, dt)

print("twist estimate [m/s, m/s, rad/s]:", np.round(estimate.twist, 4))
print("slip ratio of roll_1:", round(float(estimate.slip[0]), 3))
print("joints used (no slip):", estimate.subset.astype(int))

wrench = np.array([20.0, 0.0, 0.0])  # [N, N, N m] body frame, e.g. from a control law
for mode in ("pinv", "qp"):
    allocation = Allocator(vehicle, mode=mode).allocate(wrench, steer, estimate.slip)
    delivered = C.T @ allocation.torques  # the task-space force the torques give
    print(
        f"{mode}: roll torques [N m] {np.round(allocation.torques[0::2], 3)}, "
        f"status {allocation.status}, delivered {np.round(delivered, 3)}"
    )
