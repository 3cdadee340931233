"""The controller modes: an ablation from the classic baseline to ours
(:mod:`allocator.control.controller` has the table)."""

from __future__ import annotations

from enum import StrEnum


class ControllerMode(StrEnum):
    """A controller mode; the value is its name in configs, CLI arguments, messages
    (``mode`` of ``pcv.v1.TorqueCommand``, a string on the wire), recordings and JSON."""

    NAIVE = "naive"  #: least-squares odometry over all joints, pseudo-inverse
    PD = "pd"  #: minimum-variance subset odometry, pseudo-inverse
    PINV = "pinv"  #: as pd, plus the slip-driven null-space term (the paper's law)
    QP = "qp"  #: as pd, allocation by the slip-weighted QP with friction cones


#: the controller modes in ablation order (:class:`ControllerMode` members)
CONTROLLER_MODES = tuple(ControllerMode)
