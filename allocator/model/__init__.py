"""The vehicle model: geometry, kinematics (eq. 3-13), reduced dynamics (eq. 12)."""
