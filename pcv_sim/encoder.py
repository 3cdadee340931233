"""Joint encoders: quantized angles and rates from count differences.

Each joint angle q [rad] is read as the nearest integer count ``n = rint((q + e) / dq)``,
``dq = 2 pi / counts_per_rev`` [rad], with optional Gaussian noise
``e ~ N(0, noise_std^2)`` [rad]. The reported angle is ``n dq`` and the rate is
the count difference over the sampling period,
``(n_k - n_{k-1}) dq / period`` [rad/s]: every rate is a multiple of
``dq / period``. Without noise a still joint reads exactly 0; with noise the
rate's standard deviation is about ``sqrt(2 noise_std^2 + dq^2 / 6) / period``.

Steering encoders are absolute (the caster angle phi is needed by the
kinematics); rolling encoders are incremental and read 0 at :meth:`Encoder.reset`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from allocator.model.kinematics import N_JOINTS, STEER
from allocator.validation import as_integer, as_number


class Encoder:
    """The eight joint encoders, sampled once per control period.

    Args:
        counts_per_rev: counts per joint revolution, >= 1.
        period: sampling period [s], > 0 (the plant's control period).
        noise_std: angle noise before quantization [rad], >= 0.
    """

    def __init__(self, counts_per_rev: int, period: float, noise_std: float = 0.0):
        self.counts_per_rev = as_integer("counts_per_rev", counts_per_rev, low=1)
        self.period = as_number("period", period, low=0.0, strict_low=True)
        self.noise_std = as_number("noise_std", noise_std, low=0.0)
        self.resolution = 2.0 * math.pi / self.counts_per_rev  # dq [rad / count]
        self.rate_resolution = self.resolution / self.period  # [rad/s per count]
        self._absolute = np.zeros(N_JOINTS, dtype=bool)
        self._absolute[STEER] = True
        self.reset(np.zeros(N_JOINTS))

    @property
    def rate_noise_std(self) -> float:
        """Standard deviation of a rate reading [rad/s]: ``sqrt(2 noise_std^2 + dq^2 / 6) / period``
        (noise plus quantization; what the estimator's rate-noise settings should match)."""
        return math.sqrt(2.0 * self.noise_std**2 + self.resolution**2 / 6.0) / self.period

    def _counts(self, positions: np.ndarray) -> np.ndarray:
        if self.noise_std > 0.0:
            positions = positions + self._rng.normal(0.0, self.noise_std, N_JOINTS)
        return np.rint(positions / self.resolution)

    def reset(self, positions: np.ndarray, seed: int = 0) -> np.ndarray:
        """Take the current true angles (8,) [rad] as the start: rolling counts
        read 0, the next rates are relative to this reading; restart the noise
        from ``seed``. Returns the (8,) measured angles [rad]."""
        self._rng = np.random.default_rng(as_integer("seed", seed, low=0))
        counts = self._counts(positions)
        offset = np.where(self._absolute, 0.0, counts)
        last = counts - offset
        self._offset, self._last = offset.tolist(), last.tolist()
        return last * self.resolution

    def sample(
        self, positions: NDArray[np.float64] | Sequence[float]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Read the encoders once (call once per period).

        Args:
            positions: (8,) true joint angles [rad], an array or a sequence of floats
                (unchecked: hot path).

        Returns:
            (8,) measured angles [rad] and (8,) rates [rad/s].
        """
        # 8 values: Python floats beat numpy. round() is np.rint (half to even) but for
        # the sign of a zero count, which np.rint keeps (a steering angle just below 0
        # reads -0.0)
        angles = positions.tolist() if isinstance(positions, np.ndarray) else positions
        if self.noise_std > 0.0:
            noise = self._rng.normal(0.0, self.noise_std, N_JOINTS).tolist()
            angles = [angle + e for angle, e in zip(angles, noise, strict=False)]
        resolution, rate_resolution, copysign = self.resolution, self.rate_resolution, math.copysign
        counts, readings, rates = [], [], []
        try:
            for angle, offset, last in zip(angles, self._offset, self._last, strict=False):
                count = (round(angle / resolution) or copysign(0.0, angle)) - offset
                counts.append(count)
                readings.append(count * resolution)
                rates.append((count - last) * rate_resolution)
        except (OverflowError, ValueError):  # a non-finite angle: numpy's inf / nan counts
            count_array = np.rint(np.array(angles, dtype=float) / resolution) - self._offset
            counts = count_array.tolist()
            readings = (count_array * resolution).tolist()
            rates = ((count_array - self._last) * rate_resolution).tolist()
        self._last = counts
        reading = np.array([readings, rates])
        return reading[0], reading[1]
