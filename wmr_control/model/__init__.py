"""The robot: its parameters, the plant (eq. 1-6), sensors, wheel odometry and its description
(URDF, footprint)."""
