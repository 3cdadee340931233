"""How a :class:`~allocator.control.controller.Controller` computes its period.

* ``numpy``: the readable reference (estimator, law and allocator in numpy and
  pinocchio), the test oracle of the other;
* ``compiled``: the same arithmetic in the C++ kernels of ``allocator._core``
  (:mod:`allocator.control.compiled`), equal to the reference up to round-off.
"""

from __future__ import annotations

from allocator.errors import InputError, shown

NUMPY, COMPILED = "numpy", "compiled"
CONTROLLER_BACKENDS = (NUMPY, COMPILED)

#: The backend of a Controller, and of a config without ``[controller] backend``: the
#: compiled kernels (the numpy reference is ~9x slower per period, docs/performance.md).
DEFAULT_BACKEND = COMPILED


def checked_backend(backend: object) -> str:
    """``backend`` if it is one of :data:`CONTROLLER_BACKENDS`.

    Raises:
        InputError: naming ``backend`` and the choices.
    """
    if not isinstance(backend, str) or backend not in CONTROLLER_BACKENDS:
        raise InputError(
            "backend",
            f"unknown controller backend {shown(backend)}; choose one of "
            f"{', '.join(CONTROLLER_BACKENDS)}",
        )
    return backend
