"""The closed loop without ROS: its configuration, the compiled loop, sweeps, pools, tuning,
convergence maps and disturbances."""
