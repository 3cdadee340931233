"""Tyre creep: each wheel stands on its own ground pad that yields to the force it takes.

A real tyre transmits force only by deforming, so its contact creeps: the rim moves
relative to the ground at a slip velocity proportional to the tangential force
(docs/plant.md, "Tyre creep"),

    v_slip,i = -c F_i    (F_i the tangential force of the ground on wheel i [N],
                          c = ``PlantConfig.creep_compliance`` [(m/s)/N]).

DART's contact has exactly this law (the slip compliance of a shape's DynamicsAspect,
ODE's force-dependent slip: it adds c / dt to the friction rows of the contact LCP),
but dartpy 6.20 binds neither its setters nor a parser that reads it. The plant
therefore builds the same law from bound parts: instead of one fixed ground box, one
box per wheel (``creep_pad_1`` .. ``creep_pad_4``, top face z = 0, friction
``ground_mu``), each on a ``TranslationalJoint2D`` (x, y) to the world with viscous
damping d and mass m, and colliding only with its own wheel. The wheel grips its pad
as before (rigid contact, Coulomb bound mu N); the pad yields to the force. DART
integrates the joint damping implicitly but solves the contact with the pad's free
inverse mass, so physics steps of dt give the steady compliance 1 / d + dt / m (to
1e-3 in tests/sim/test_creep.py): the pad's parameters are chosen so that this is c,
with a lag of a few physics steps:

    m = PAD_MASS_STEPS dt / c,    1 / d = c - dt / m = c (1 - 1 / PAD_MASS_STEPS).

The creep is isotropic (the same c along and across the wheel) and, the pads being
under the contact, the truth's contact slip (the wheel's material velocity at the
contact, relative to the world) is the creep velocity.
"""

from __future__ import annotations

import numpy as np

from allocator.extras import needs_extra

with needs_extra("sim", "pcv_sim.creep (tyre creep in the DART plant)"):
    import dartpy as dart

#: The pad's mass in units of dt / c: its creep settles in about this many physics
#: steps (the time constant is PAD_MASS_STEPS dt), and 1 / PAD_MASS_STEPS of the
#: compliance comes from the pad's inertia in the contact solve, the rest from its
#: damping.
PAD_MASS_STEPS = 4.0

#: Depth of a ground box [m] (its top face is z = 0).
GROUND_DEPTH = 1.0


def pad_parameters(creep_compliance: float, physics_dt: float) -> tuple[float, float]:
    """(mass [kg], damping [N s/m]) of a pad whose contact creeps at ``creep_compliance``
    [(m/s)/N] with physics steps of ``physics_dt`` [s] (both > 0)."""
    mass = PAD_MASS_STEPS * physics_dt / creep_compliance
    damping = 1.0 / (creep_compliance - physics_dt / mass)
    return mass, damping


def ground_box(body: dart.dynamics.BodyNode, size: float, mu: float) -> None:
    """Give ``body`` the ground's box: ``size`` square, GROUND_DEPTH deep, top face at
    the body's z = 0, friction ``mu``."""
    shape_node = body.createShapeNode(dart.dynamics.BoxShape([size, size, GROUND_DEPTH]))
    shape_node.setRelativeTranslation([0.0, 0.0, -GROUND_DEPTH / 2])
    shape_node.createVisualAspect()
    shape_node.createCollisionAspect()
    shape_node.createDynamicsAspect().setFrictionCoeff(mu)


def add_creep_pads(
    world: dart.simulation.World,
    vehicle: dart.dynamics.Skeleton,
    wheels: list[dart.dynamics.BodyNode],
    *,
    creep_compliance: float,
    physics_dt: float,
    ground_size: float,
    ground_mu: float,
) -> list[dart.dynamics.BodyNode]:
    """Add one creep pad per wheel to ``world`` (after the ``vehicle`` skeleton) and
    blacklist every pair but (pad i, wheel i) in the world's collision filter.

    Args:
        world: the DART world.
        vehicle: the vehicle's skeleton (its bodies other than the wheels never touch
            a pad).
        wheels: the wheel bodies, caster order.
        creep_compliance: c [(m/s)/N], > 0.
        physics_dt: the world's time step [s].
        ground_size: side of each pad's box [m].
        ground_mu: the pads' friction [-].

    Returns:
        The pads' bodies, caster order.
    """
    mass, damping = pad_parameters(creep_compliance, physics_dt)
    collision_filter = world.getConstraintSolver().getCollisionOption().collisionFilter
    vehicle_bodies = [vehicle.getBodyNode(k) for k in range(vehicle.getNumBodyNodes())]
    pads: list[dart.dynamics.BodyNode] = []
    for i, wheel in enumerate(wheels):
        skeleton = dart.dynamics.Skeleton(f"creep_pad_{i + 1}")
        joint, pad = skeleton.createTranslationalJoint2DAndBodyNodePair(None)  # x, y
        joint.setDampingCoefficient(0, damping)
        joint.setDampingCoefficient(1, damping)
        pad.setInertia(dart.dynamics.Inertia(mass, [0.0, 0.0, 0.0], np.eye(3) * mass))
        ground_box(pad, ground_size, ground_mu)
        world.addSkeleton(skeleton)
        for body in vehicle_bodies:
            if body.getName() != wheel.getName():
                collision_filter.addBodyNodePairToBlackList(pad, body)
        for other in pads:
            collision_filter.addBodyNodePairToBlackList(pad, other)
        pads.append(pad)
    return pads
