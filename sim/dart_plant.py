"""The DART plant: the vehicle's URDF on a flat ground, behind emulated motor drivers.

World: the skeleton of :meth:`allocator.vehicle.Vehicle.urdf` (a free-floating
chassis, 4 x (steering revolute about z, rolling revolute about y), sphere
collision wheels of radius r) and a fixed box whose top face is the plane z = 0
with friction ``ground_mu`` (1 by default). DART takes the smaller friction of
the two bodies in contact, so setting each wheel's friction every physics step
from the terrain model sets the contact's friction. Self-collision and
deactivation (sleeping) are off.

Each control period: the command goes to the :class:`~sim.motor_driver.MotorDriver`;
then for each physics step the terrain sets the wheels' mu at their contact
points, the drivers turn the command into joint torques from the true joint
rates, and DART steps; finally the :class:`~sim.encoder.Encoder` is sampled.
Time runs from ``-settle_time`` (spawn, wheels ``spawn_clearance`` above the
ground, zero torques) to 0 (reset returns frame 0), then ``control_period`` per
step. Runs are deterministic: same configuration and seed, bit-identical results.
"""

from __future__ import annotations

import math
from collections.abc import Mapping

import dartpy as dart
import numpy as np

from allocator.config import Table
from allocator.kinematics import JOINT_NAMES, N_CASTERS, N_JOINTS, STEER
from allocator.vehicle import Vehicle

from .checks import as_integer, as_table
from .encoder import Encoder
from .errors import PlantError
from .motor_driver import MotorDriver, MotorDriverConfig
from .plant import EncoderFrame, Plant, PlantConfig, PlantTruth
from .terrain import FrictionModel, UniformFriction, terrain_from_dict


class DartPlant(Plant):
    """The simulated vehicle.

    Args:
        vehicle: the vehicle (URDF, torque limits, friction, encoder counts).
        config: simulation parameters.
        motor_driver: driver and encoder parameters.
        terrain: friction model (default: uniform ``vehicle.mu``).
    """

    def __init__(self, vehicle: Vehicle, config: PlantConfig | None = None,
                 motor_driver: MotorDriverConfig | None = None,
                 terrain: FrictionModel | None = None):
        self.vehicle = vehicle
        self.config = config or PlantConfig()
        self.terrain = terrain or UniformFriction(vehicle.mu)
        self.driver = MotorDriver(vehicle, motor_driver)
        driver_config = self.driver.config
        self.encoder = Encoder(driver_config.counts_per_rev or vehicle.counts_per_rev,
                               self.config.control_period, driver_config.encoder_noise_std)
        self._substeps = self.config.substeps
        self._caster_axes = [  # wheel axle below each steering axis, in L [m]
            (vehicle.caster_distance * math.cos(beta), vehicle.caster_distance * math.sin(beta),
             -vehicle.steer_axis_drop) for beta in vehicle.caster_angles]
        self._no_xy = np.full((N_CASTERS, 2), np.nan)  # for models that ignore positions
        self._world: dart.simulation.World | None = None
        self._frame: EncoderFrame | None = None

    @classmethod
    def from_tables(cls, vehicle: Vehicle, root: Mapping | Table) -> "DartPlant":
        """Build from a parsed config holding optional ``[plant]``, ``[motor_driver]``
        and ``[terrain]`` tables (other keys of ``root`` are ignored).

        Raises:
            ConfigError: naming the dotted key and the bad value.
        """
        root = as_table(root, "")
        terrain = root.table("terrain", required=False)
        return cls(vehicle, PlantConfig.from_dict(root.table("plant", required=False)),
                   MotorDriverConfig.from_dict(root.table("motor_driver", required=False)),
                   terrain_from_dict(terrain) if terrain.data else None)

    # -- world construction -------------------------------------------------------------
    def _build_world(self) -> None:
        vehicle, config = self.vehicle, self.config
        world = dart.simulation.World()
        world.setTimeStep(config.physics_dt)
        world.setGravity([0.0, 0.0, -vehicle.gravity])
        options = world.getDeactivationOptions()
        options.mEnabled = False
        world.setDeactivationOptions(options)

        skel = dart.utils.DartLoader().parseSkeletonString(vehicle.urdf(), dart.common.Uri())
        if skel is None:
            raise PlantError("DART could not parse the vehicle's URDF")
        ground = dart.dynamics.Skeleton("ground")
        _, ground_body = ground.createWeldJointAndBodyNodePair(None)
        depth = 1.0
        shape_node = ground_body.createShapeNode(
            dart.dynamics.BoxShape([config.ground_size, config.ground_size, depth]))
        shape_node.setRelativeTranslation([0.0, 0.0, -depth / 2])
        shape_node.createVisualAspect()
        shape_node.createCollisionAspect()
        shape_node.createDynamicsAspect().setFrictionCoeff(config.ground_mu)
        world.addSkeleton(skel)
        world.addSkeleton(ground)

        # joint order of the project -> DART dof index
        self._dofs = np.array([skel.getJoint(name).getIndexInSkeleton(0) for name in JOINT_NAMES])
        self._steer_dofs = self._dofs[STEER]
        self._steer_dof_list = self._steer_dofs.tolist()
        self._chassis = skel.getBodyNode("chassis")
        self._wheels = [skel.getBodyNode(f"wheel_{i}") for i in range(1, N_CASTERS + 1)]
        self._wheel_friction = [_collision_dynamics(wheel) for wheel in self._wheels]
        self._world, self._skel = world, skel
        self._forces = np.zeros(skel.getNumDofs())

        x, y, psi = config.initial_pose
        positions = np.zeros(skel.getNumDofs())
        positions[0:3] = (0.0, 0.0, psi)  # FreeJoint: rotation vector, then translation
        positions[3:6] = (x, y, vehicle.wheel_radius + vehicle.steer_axis_drop
                          + config.spawn_clearance)
        positions[self._steer_dofs] = config.initial_steer
        skel.setPositions(positions)

    # -- stepping -------------------------------------------------------------------------
    def _casters_in_world(self, positions: np.ndarray) -> tuple[list, list, list]:
        """Chassis rotation and, per caster, the wheel centre and heading, in W.

        Pure Python on the generalized coordinates (cheaper than DART's transforms
        per step): the FreeJoint's positions are (rotation vector, translation) of
        the body frame L in W.

        Returns:
            rotation: 3 x 3 nested lists, L to W;
            centers: 4 (x, y) wheel centres [m], i.e. the contact points of spheres
                on z = 0;
            headings: 4 unit (x, y) caster headings, R (cos phi, sin phi, 0) on the ground.
        """
        q = positions.tolist()
        rotation = _rotation_from_vector(q[0], q[1], q[2])
        (r00, r01, r02), (r10, r11, r12), _ = rotation
        b = self.vehicle.caster_offset
        centers, headings = [], []
        for (ax, ay, az), dof in zip(self._caster_axes, self._steer_dof_list):
            cos, sin = math.cos(q[dof]), math.sin(q[dof])
            ox, oy = ax - b * cos, ay - b * sin  # wheel centre in L [m]
            centers.append((q[3] + r00 * ox + r01 * oy + r02 * az,
                            q[4] + r10 * ox + r11 * oy + r12 * az))
            hx, hy = r00 * cos + r01 * sin, r10 * cos + r11 * sin
            norm = math.hypot(hx, hy)
            headings.append((hx / norm, hy / norm))
        return rotation, centers, headings

    def _physics_step(self, with_drivers: bool) -> None:
        skel = self._skel
        time = self._step_index * self.config.physics_dt
        xy = (np.array(self._casters_in_world(skel.getPositions())[1])
              if self.terrain.uses_position else self._no_xy)
        mu = self.terrain.evaluate(time, xy).tolist()
        if mu != self._terrain_mu:  # setting the same friction again is wasted time
            self._terrain_mu = mu
            ground = self.config.ground_mu
            self._mu = [value if value < ground else ground for value in mu]
            for aspect, value in zip(self._wheel_friction, self._mu):
                aspect.setFrictionCoeff(value)
        if with_drivers:
            rates = skel.getVelocities()[self._dofs]
            self._forces[self._dofs] = self.driver.step(rates, time, self.config.physics_dt)
            skel.setForces(self._forces)
        self._world.step()
        self._step_index += 1

    def _sample_encoders(self) -> EncoderFrame:
        positions = self._skel.getPositions()
        if not math.isfinite(positions.dot(positions)):
            raise PlantError(f"simulation diverged at t = {self.time:.4f} s: "
                             f"non-finite state {positions.tolist()}")
        angles, rates = self.encoder.sample(positions[self._dofs])
        self._seq += 1
        self._frame = EncoderFrame(self._seq, self.time, angles, rates, self.driver.take_flags())
        return self._frame

    def reset(self, seed: int = 0) -> EncoderFrame:
        """Build a fresh world, spawn the vehicle, settle it with zero torques for
        ``settle_time``, then zero the encoders and the clock.

        Args:
            seed: non-negative int; seeds the terrain's random processes and the
                encoder noise.
        """
        seed = as_integer("seed", seed, low=0)
        self.close()
        self._terrain_mu: list[float] = []
        self._build_world()
        self.terrain.reset(seed)
        self._step_index = -self.config.settle_steps
        for _ in range(self.config.settle_steps):
            self._physics_step(with_drivers=False)
        self.driver.reset(stamp=0.0)
        angles = self.encoder.reset(self._skel.getPositions()[self._dofs], seed=seed)
        self._seq = 0
        self._frame = EncoderFrame(0, 0.0, angles, np.zeros(N_JOINTS), self.driver.take_flags())
        return self._frame

    def step(self, torque_cmd: np.ndarray | None) -> EncoderFrame:
        """Apply ``torque_cmd`` (8,) [N m] through the drivers for one control period.

        Args:
            torque_cmd: motor torque commands in joint order, or ``None`` when no
                command arrived (the drivers hold the last one; watchdog).

        Raises:
            InputError: the command has the wrong shape or non-finite entries.
            PlantError: not reset, closed, or the simulation diverged.
        """
        self._require_world()
        if torque_cmd is not None:
            self.driver.command(torque_cmd, self.time)
        for _ in range(self._substeps):
            self._physics_step(with_drivers=True)
        return self._sample_encoders()

    def observe(self) -> EncoderFrame:
        """The latest encoder frame."""
        self._require_world()
        return self._frame

    def truth(self) -> PlantTruth:
        """Pose, body twist, per-wheel contact slip velocity, mu and contact points now
        (evaluation only)."""
        self._require_world()
        world = dart.dynamics.Frame.World()
        positions, rates = self._skel.getPositions(), self._skel.getVelocities()
        rotation, centers, headings = self._casters_in_world(positions)
        psi = math.atan2(rotation[1][0], rotation[0][0])
        # [w; v] of L's origin in W
        _, _, wz, vx, vy, _ = self._chassis.getSpatialVelocity(world, world).tolist()
        cos, sin = math.cos(psi), math.sin(psi)
        twist = [cos * vx + sin * vy, -sin * vx + cos * vy, wz]
        r = self.vehicle.wheel_radius
        slip = []
        for wheel, (hx, hy) in zip(self._wheels, headings):
            wx, wy, _, vx, vy, _ = wheel.getSpatialVelocity(world, world).tolist()
            cx, cy = vx - r * wy, vy + r * wx  # material point at the contact: v + w x (-r e_z)
            slip.append((hx * cx + hy * cy, -hy * cx + hx * cy))
        return PlantTruth(self.time, np.array([positions[3], positions[4], psi]), np.array(twist),
                          np.array(slip), np.array(self._mu), np.array(centers),
                          positions[self._dofs], rates[self._dofs])

    @property
    def time(self) -> float:
        """Simulation time [s] (0 at the end of ``reset``)."""
        return self._step_index * self.config.physics_dt

    @property
    def skeleton(self) -> dart.dynamics.Skeleton:
        """The vehicle's DART skeleton (for viewers and diagnostics; do not step it)."""
        self._require_world()
        return self._skel

    @property
    def wheel_mu(self) -> np.ndarray:
        """(4,) friction coefficient in effect at each wheel [-]."""
        self._require_world()
        return np.array(self._mu)

    def close(self) -> None:
        """Drop the DART world (``reset`` builds a new one)."""
        self._world = None
        self._skel = None

    def _require_world(self) -> None:
        if self._world is None:
            raise PlantError("the plant has no world: call reset() first (or it was closed)")


def _collision_dynamics(body: dart.dynamics.BodyNode) -> dart.dynamics.DynamicsAspect:
    """The DynamicsAspect of ``body``'s collision shape (the one that sets contact friction)."""
    for index in range(body.getNumShapeNodes()):
        node = body.getShapeNode(index)
        if node.hasCollisionAspect() and node.hasDynamicsAspect():
            return node.getDynamicsAspect()
    raise PlantError(f"body {body.getName()} has no collision shape with dynamics")


def _rotation_from_vector(x: float, y: float, z: float) -> list[list[float]]:
    """Rotation matrix (3 x 3 nested lists) of the rotation vector (x, y, z) [rad] (Rodrigues)."""
    angle = math.sqrt(x * x + y * y + z * z)
    if angle < 1e-12:
        return [[1.0, -z, y], [z, 1.0, -x], [-y, x, 1.0]]  # first order
    c, s = math.cos(angle), math.sin(angle)
    x, y, z = x / angle, y / angle, z / angle
    t = 1.0 - c
    return [[c + x * x * t, x * y * t - z * s, x * z * t + y * s],
            [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
            [z * x * t - y * s, z * y * t + x * s, c + z * z * t]]
