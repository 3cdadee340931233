"""The DART plant: the vehicle's URDF on a flat ground, behind emulated motor drivers.

World: the skeleton of :func:`allocator.model.urdf.vehicle_urdf` (a free-floating
chassis, 4 x (steering revolute about z, rolling revolute about y), sphere
collision wheels of radius r) and a fixed box whose top face is the plane z = 0
with friction ``ground_mu`` (1 by default). DART takes the smaller friction of
the two bodies in contact, so setting each wheel's friction every physics step
from the terrain model sets the contact's friction. Self-collision and
deactivation (sleeping) are off. With tyre creep (``creep_compliance`` > 0) the
ground is instead one yielding pad per wheel (:mod:`pcv_sim.creep`).

Each control period: the command goes to the :class:`~pcv_sim.motor_driver.MotorDriver`;
then for each physics step the terrain sets the wheels' mu at their contact
points, the drivers turn the command into joint torques from the true joint
rates, and DART steps; finally the :class:`~pcv_sim.encoder.Encoder` is sampled.
Time runs from ``-settle_time`` (spawn, wheels ``spawn_clearance`` above the
ground, zero torques) to 0 (reset returns frame 0), then ``control_period`` per
step. Runs are deterministic: same configuration and seed, bit-identical results.
"""

from __future__ import annotations

import functools
import math
import operator
from collections.abc import Mapping
from typing import Any

import numpy as np

from allocator.config import Table
from allocator.errors import PlantError
from allocator.extras import needs_extra
from allocator.model.kinematics import JOINT_NAMES, N_CASTERS, N_JOINTS, STEER
from allocator.model.urdf import vehicle_urdf
from allocator.model.vehicle import Vehicle
from allocator.validation import as_integer
from pcv_sim.checks import as_table
from pcv_sim.creep import add_creep_pads, ground_box
from pcv_sim.encoder import Encoder
from pcv_sim.motor_driver import MotorDriver, MotorDriverConfig
from pcv_sim.plant import (
    COMPILED,
    DEFAULT_PLANT_BACKEND,
    EncoderFrame,
    Plant,
    PlantConfig,
    PlantTruth,
    checked_plant_backend,
)
from pcv_sim.terrain import FrictionModel, UniformFriction, terrain_from_dict

with needs_extra("sim", "pcv_sim.dart_plant (the DART plant)"):
    import dartpy as dart


class DartPlant(Plant):
    """The simulated vehicle.

    Args:
        vehicle: the vehicle (URDF, torque limits, friction, encoder counts).
        config: simulation parameters.
        motor_driver: driver and encoder parameters.
        terrain: friction model (default: uniform ``vehicle.mu``).
        backend: ``"compiled"`` (drivers, encoders and truth in C++,
            :mod:`pcv_sim.compiled_plant`) or ``"python"`` (the reference); their outputs
            are bit-identical.

    Raises:
        InputError: an unknown backend.
    """

    def __init__(
        self,
        vehicle: Vehicle,
        config: PlantConfig | None = None,
        motor_driver: MotorDriverConfig | None = None,
        terrain: FrictionModel | None = None,
        backend: str = DEFAULT_PLANT_BACKEND,
    ):
        self.vehicle = vehicle
        self.config = config or PlantConfig()
        self.terrain = terrain or UniformFriction(vehicle.mu)
        self.backend = checked_plant_backend(backend)
        self._compiled = self.backend == COMPILED
        driver_class, encoder_class = MotorDriver, Encoder
        if self._compiled:
            from pcv_sim.compiled_plant import CompiledEncoder, CompiledMotorDriver

            driver_class, encoder_class = CompiledMotorDriver, CompiledEncoder
        self.driver = driver_class(vehicle, motor_driver)
        driver_config = self.driver.config
        self.encoder = encoder_class(
            driver_config.counts_per_rev or vehicle.counts_per_rev,
            self.config.control_period,
            driver_config.encoder_noise_std,
        )
        self._substeps = self.config.substeps
        self._physics_dt = self.config.physics_dt
        self._ground_mu = self.config.ground_mu
        self._wheel_radius = vehicle.wheel_radius
        self._caster_offset = vehicle.caster_offset
        self._caster_axes = [  # wheel axle below each steering axis, in L [m]
            (
                vehicle.caster_distance * math.cos(beta),
                vehicle.caster_distance * math.sin(beta),
                -vehicle.steer_axis_drop,
            )
            for beta in vehicle.caster_angles
        ]
        self._world: dart.simulation.World | None = None
        self._frame: EncoderFrame | None = None
        # set by reset() (step, observe and truth need a world, hence a reset first)
        self._step_index: int
        self._seq: int
        self._terrain_mu: list[float]
        self._mu: list[float]
        self._geometry_cache: tuple[tuple[float, ...], list[Any], list[Any]]
        self._positions_at: int | None
        self._q_array: np.ndarray  # the compiled backend's copies of the state
        self._qdot_array: np.ndarray
        self._velocities_at: int | None
        self._geometry_at: int | None
        self._forget_state()

    @classmethod
    def from_tables(cls, vehicle: Vehicle, root: Mapping | Table) -> DartPlant:
        """Build from a parsed config holding optional ``[plant]``, ``[motor_driver]``
        and ``[terrain]`` tables (other keys of ``root`` are ignored).

        Raises:
            ConfigError: naming the dotted key and the bad value.
        """
        root = as_table(root, "")
        terrain = root.table("terrain", required=False)
        return cls(
            vehicle,
            PlantConfig.from_dict(root.table("plant", required=False)),
            MotorDriverConfig.from_dict(root.table("motor_driver", required=False)),
            terrain_from_dict(terrain) if terrain.data else None,
        )

    # -- world construction -------------------------------------------------------------
    def _build_world(self) -> None:
        vehicle, config = self.vehicle, self.config
        world = dart.simulation.World()
        world.setTimeStep(config.physics_dt)
        world.setGravity([0.0, 0.0, -vehicle.gravity])
        options = world.getDeactivationOptions()
        options.mEnabled = False
        world.setDeactivationOptions(options)

        skel = dart.utils.DartLoader().parseSkeletonString(vehicle_urdf(vehicle), dart.common.Uri())
        if skel is None:
            raise PlantError("DART could not parse the vehicle's URDF")
        world.addSkeleton(skel)
        wheels = [skel.getBodyNode(f"wheel_{i}") for i in range(1, N_CASTERS + 1)]
        if config.creep_compliance > 0.0:  # a pad per wheel that yields to its force
            add_creep_pads(
                world,
                skel,
                wheels,
                creep_compliance=config.creep_compliance,
                physics_dt=config.physics_dt,
                ground_size=config.ground_size,
                ground_mu=config.ground_mu,
            )
        else:
            ground = dart.dynamics.Skeleton("ground")
            _, ground_body = ground.createWeldJointAndBodyNodePair(None)
            ground_box(ground_body, config.ground_size, config.ground_mu)
            world.addSkeleton(ground)

        # joint order of the project -> DART dof index
        self._dofs = np.array([skel.getJoint(name).getIndexInSkeleton(0) for name in JOINT_NAMES])
        # gathers on Python lists: DART's dof order -> joint order, and joint torques
        # (plus a 0 for the FreeJoint's dofs, index N_JOINTS) -> DART's dof order
        self._joint_values = operator.itemgetter(*self._dofs.tolist())
        joint_of_dof = dict(zip(self._dofs.tolist(), range(N_JOINTS), strict=False))
        self._dof_forces = operator.itemgetter(
            *[joint_of_dof.get(dof, N_JOINTS) for dof in range(skel.getNumDofs())]
        )
        self._steer_dofs = self._dofs[STEER]
        self._steer_dof_list = self._steer_dofs.tolist()
        self._chassis = skel.getBodyNode("chassis")
        self._wheels = wheels
        # [w; v] in W of L's origin and of each wheel centre, DART's very numbers at a
        # third of the cost of BodyNode.getSpatialVelocity (the binding of a Frame
        # method on a BodyNode pays for casting it to its virtual base, ~7 us): for the
        # chassis, a SimpleFrame fixed at its origin (identity offset, no dynamics);
        # for a wheel, whose COM is its origin (the URDF's), BodyNode.getCOMSpatialVelocity.
        world_frame = dart.dynamics.Frame.World()
        self._chassis_origin = dart.dynamics.SimpleFrame(self._chassis, "chassis_origin")
        self._chassis_velocity = functools.partial(
            self._chassis_origin.getSpatialVelocity, world_frame, world_frame
        )
        self._wheel_velocity = [
            functools.partial(
                wheel.getCOMSpatialVelocity
                if not np.any(wheel.getLocalCOM())
                else wheel.getSpatialVelocity,
                world_frame,
                world_frame,
            )
            for wheel in self._wheels
        ]
        self._wheel_friction = [_collision_dynamics(wheel) for wheel in self._wheels]
        self._world, self._skel = world, skel
        if self._compiled:
            self._build_kernels()

        x, y, psi = config.initial_pose
        positions = np.zeros(skel.getNumDofs())
        positions[0:3] = (0.0, 0.0, psi)  # FreeJoint: rotation vector, then translation
        positions[3:6] = (
            x,
            y,
            vehicle.wheel_radius + vehicle.steer_axis_drop + config.spawn_clearance,
        )
        positions[self._steer_dofs] = config.initial_steer
        skel.setPositions(positions)

    def _build_kernels(self) -> None:
        """The compiled backend's calls on DART's dof order (after ``_build_world``)."""
        from pcv_sim.compiled_plant import CompiledEncoder, CompiledMotorDriver, CompiledTruth

        assert isinstance(self.driver, CompiledMotorDriver)
        assert isinstance(self.encoder, CompiledEncoder)
        n_dofs = self._skel.getNumDofs()
        self._drive = self.driver.map_dofs(self._dofs.tolist(), n_dofs, self._physics_dt)
        self.encoder.map_dofs(self._dofs.tolist(), n_dofs)
        self._truth_kernel = CompiledTruth(
            self._caster_axes, self._caster_offset, self._wheel_radius, self._dofs.tolist(), n_dofs
        )
        self._forces = np.zeros(n_dofs)  # DART's dof order; setForces copies it

    # -- stepping -------------------------------------------------------------------------
    def _geometry(self) -> tuple[tuple[float, ...], list[Any], list[Any]]:
        """Chassis rotation, caster angles and wheel centres of the current state.

        Pure Python on the generalized coordinates (cheaper than DART's transforms):
        the FreeJoint's positions are (rotation vector, translation) of L in W.
        Computed once per physics step (terrain and truth share it).

        Returns:
            rotation: the first two rows (r00, r01, r02, r10, r11, r12) of the L-to-W
                rotation (Rodrigues);
            steer: per caster, (cos phi, sin phi);
            centers: per caster, the wheel centre (x, y) in W [m], i.e. the contact
                point of a sphere on z = 0.
        """
        if self._geometry_at == self._step_index:
            return self._geometry_cache
        q = self._positions()
        x, y, z = q[0], q[1], q[2]
        angle = math.sqrt(x * x + y * y + z * z)
        if angle < 1e-12:  # first order
            rotation = 1.0, -z, y, z, 1.0, -x
        else:
            c, s = math.cos(angle), math.sin(angle)
            x, y, z = x / angle, y / angle, z / angle
            t = 1.0 - c
            rotation = (
                c + x * x * t,
                x * y * t - z * s,
                x * z * t + y * s,
                y * x * t + z * s,
                c + y * y * t,
                y * z * t - x * s,
            )
        r00, r01, r02, r10, r11, r12 = rotation
        x, y, b = q[3], q[4], self._caster_offset
        steer, centers = [], []
        for (ax, ay, az), dof in zip(self._caster_axes, self._steer_dof_list, strict=False):
            cos, sin = math.cos(q[dof]), math.sin(q[dof])
            ox, oy = ax - b * cos, ay - b * sin  # wheel centre in L [m]
            steer.append((cos, sin))
            centers.append((x + r00 * ox + r01 * oy + r02 * az, y + r10 * ox + r11 * oy + r12 * az))
        self._geometry_cache = rotation, steer, centers
        self._geometry_at = self._step_index
        return self._geometry_cache

    # The skeleton's positions and velocities change only in world.step: each is read
    # from DART once per physics step (by whoever needs it first: encoders, truth,
    # terrain, drivers) and kept, with the step index it belongs to, as a list (the
    # plant owns the skeleton: nothing else may change its state).
    def _forget_state(self) -> None:
        self._positions_at = self._velocities_at = self._geometry_at = None

    def _positions(self) -> list[float]:
        if self._positions_at != self._step_index:
            self._q = self._skel.getPositions().tolist()
            self._positions_at = self._step_index
        return self._q

    def _velocities(self) -> list[float]:
        if self._velocities_at != self._step_index:
            self._qdot = self._skel.getVelocities().tolist()
            self._velocities_at = self._step_index
        return self._qdot

    def _physics_step(self, with_drivers: bool) -> None:
        skel, terrain = self._skel, self.terrain
        time = self._step_index * self._physics_dt
        if terrain.uses_position:
            mu = terrain.values(time, self._geometry()[2])
        else:
            mu = terrain.values(time, None)
        if mu != self._terrain_mu:  # setting the same friction again is wasted time
            self._set_mu(mu)
        if with_drivers:
            rates = self._velocities()
            torques = self.driver.step_values(self._joint_values(rates), time, self._physics_dt)
            torques.append(0.0)
            skel.setForces(np.array(self._dof_forces(torques)))
        assert self._world is not None  # built by reset()
        self._world.step()
        self._step_index += 1

    def _set_mu(self, mu: list[float]) -> None:
        """Set the wheels' friction to the terrain's ``mu`` (capped by the ground's)."""
        self._terrain_mu = mu
        ground, current = self._ground_mu, self._mu
        for i, value in enumerate(mu):
            value = value if value < ground else ground
            if value != current[i]:
                current[i] = value
                self._wheel_friction[i].setFrictionCoeff(value)

    def _sample_encoders(self) -> EncoderFrame:
        q = self._q = self._skel.getPositions().tolist()  # kept for truth() and the terrain
        self._positions_at = self._step_index
        if not math.isfinite(sum(map(operator.mul, q, q))):  # a non-finite or huge entry
            raise PlantError(f"simulation diverged at t = {self.time:.4f} s: non-finite state {q}")
        angles, rates = self.encoder.sample(self._joint_values(q))
        self._seq += 1
        self._frame = EncoderFrame(
            self._seq, self._step_index * self._physics_dt, angles, rates, self.driver.take_flags()
        )
        return self._frame

    # The compiled backend's versions of the three above: the same DART calls, with the
    # arithmetic in pcv_sim._plant and the state kept as DART's arrays.
    def _position_array(self) -> np.ndarray:
        if self._positions_at != self._step_index:
            self._q_array = self._skel.getPositions()
            self._positions_at = self._step_index
        return self._q_array

    def _velocity_array(self) -> np.ndarray:
        if self._velocities_at != self._step_index:
            self._qdot_array = self._skel.getVelocities()
            self._velocities_at = self._step_index
        return self._qdot_array

    def _physics_step_compiled(self, with_drivers: bool) -> None:
        terrain = self.terrain
        time = self._step_index * self._physics_dt
        if terrain.uses_position:
            mu = terrain.values(time, self._truth_kernel.contact_points(self._position_array()))
        else:
            mu = terrain.values(time, None)
        if mu != self._terrain_mu:
            self._set_mu(mu)
        if with_drivers:
            self._drive(self._velocity_array(), time, self._forces)
            self._skel.setForces(self._forces)
        assert self._world is not None  # built by reset()
        self._world.step()
        self._step_index += 1

    def _sample_encoders_compiled(self) -> EncoderFrame:
        from pcv_sim.compiled_plant import finite_state

        q = self._q_array = self._skel.getPositions()  # kept for truth() and the terrain
        self._positions_at = self._step_index
        if not finite_state(q):
            raise PlantError(
                f"simulation diverged at t = {self.time:.4f} s: non-finite state {q.tolist()}"
            )
        angles, rates = self.encoder.sample_dofs(q)  # type: ignore[attr-defined]
        self._seq += 1
        self._frame = EncoderFrame(
            self._seq, self._step_index * self._physics_dt, angles, rates, self.driver.take_flags()
        )
        return self._frame

    def _truth_of(self, array: np.ndarray) -> PlantTruth:
        """The truth of both backends' packed (42,) array: pose, twist, contact slip (4, 2),
        mu, contact points (4, 2), joint positions and rates; the fields are views."""
        pairs = array.reshape(-1, 2)
        return PlantTruth(
            self._step_index * self._physics_dt,
            array[0:3],
            array[3:6],
            pairs[3:7],
            array[14:18],
            pairs[9:13],
            array[26:34],
            array[34:42],
        )

    def _truth_compiled(self) -> PlantTruth:
        wheel = self._wheel_velocity
        array = np.empty(42)
        self._truth_kernel.values(
            self._position_array(),
            self._velocity_array(),
            self._chassis_velocity(),
            wheel[0](),
            wheel[1](),
            wheel[2](),
            wheel[3](),
            self._mu,
            array,
        )
        return self._truth_of(array)

    def reset(self, seed: int = 0) -> EncoderFrame:
        """Build a fresh world, spawn the vehicle, settle it with zero torques for
        ``settle_time``, then zero the encoders and the clock.

        Args:
            seed: non-negative int; seeds the terrain's random processes and the
                encoder noise.
        """
        seed = as_integer("seed", seed, low=0)
        self.close()
        self._forget_state()
        self._terrain_mu = []
        self._mu = [math.nan] * N_CASTERS  # in effect (NaN: not set yet)
        self._build_world()
        self.terrain.reset(seed)
        self._step_index = -self.config.settle_steps
        physics_step = self._physics_step_compiled if self._compiled else self._physics_step
        for _ in range(self.config.settle_steps):
            physics_step(False)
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
        if self._world is None:
            self._require_world()
        if torque_cmd is not None:
            self.driver.command(torque_cmd, self._step_index * self._physics_dt)
        if self._compiled:
            for _ in range(self._substeps):
                self._physics_step_compiled(True)
            return self._sample_encoders_compiled()
        for _ in range(self._substeps):
            self._physics_step(True)
        return self._sample_encoders()

    def observe(self) -> EncoderFrame:
        """The latest encoder frame."""
        self._require_world()
        assert self._frame is not None  # set by reset()
        return self._frame

    def truth(self) -> PlantTruth:
        """Pose, body twist, per-wheel contact slip velocity, mu and contact points now
        (evaluation only)."""
        if self._world is None:
            self._require_world()
        if self._compiled:
            return self._truth_compiled()
        q = self._positions()
        rotation, steer, centers = self._geometry()
        r00, r01, _, r10, r11, _ = rotation
        psi = math.atan2(r10, r00)
        # [w; v] of L's origin in W
        _, _, wz, vx, vy, _ = self._chassis_velocity().tolist()
        cos, sin = math.cos(psi), math.sin(psi)
        r = self._wheel_radius
        values = [q[3], q[4], psi, cos * vx + sin * vy, -sin * vx + cos * vy, wz]
        for wheel_velocity, (cos, sin) in zip(self._wheel_velocity, steer, strict=False):
            hx, hy = r00 * cos + r01 * sin, r10 * cos + r11 * sin  # caster heading in W
            norm = math.hypot(hx, hy)
            hx, hy = hx / norm, hy / norm
            wx, wy, _, vx, vy, _ = wheel_velocity().tolist()
            cx, cy = vx - r * wy, vy + r * wx  # material point at the contact: v + w x (-r e_z)
            values += (hx * cx + hy * cy, -hy * cx + hx * cy)
        values += self._mu
        for point in centers:
            values += point
        values += self._joint_values(q)
        rates = self._velocities()
        values += self._joint_values(rates)
        array = np.array(values)  # one array; the fields are views of it
        return self._truth_of(array)

    @property
    def time(self) -> float:
        """Simulation time [s] (0 at the end of ``reset``)."""
        return self._step_index * self.config.physics_dt

    @property
    def skeleton(self) -> dart.dynamics.Skeleton:
        """The vehicle's DART skeleton (for viewers and diagnostics; do not step it or set
        its state: the plant reads each physics step's state once and keeps it)."""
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
        self._chassis_origin = None
        self._forget_state()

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
