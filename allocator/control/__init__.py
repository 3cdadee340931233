"""The control law (eq. 19-22), trajectories, and the controller that closes one period."""
