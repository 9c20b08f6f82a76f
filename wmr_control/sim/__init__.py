"""The closed loop without ROS: its configuration, the compiled loop, sweeps, pools, tuning,
convergence maps and disturbances."""

# The FBL variants a convergence map compares (``convergence.VARIANTS``'s keys, tested equal).
FBL_VARIANTS = ("paper", "curvature", "chord")
