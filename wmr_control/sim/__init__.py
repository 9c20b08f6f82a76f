"""The closed loop without ROS: its configuration, the compiled loop, sweeps, pools, tuning,
convergence maps and disturbances."""

# The FBL variants a convergence map compares (``convergence.VARIANTS``'s keys, tested equal).
FBL_VARIANTS = ("paper", "curvature", "chord")

# What the outer loop sees of the robot (``config.LoopConfig.feedback``, ``wmr bringup
# --feedback``, the launch file's ``feedback``): the plant's pose (sim_plant's odom), or the
# wheel odometry (dead reckoning of the wheel angles, as diff_drive's ``wheel_odom``).
FEEDBACKS = ("truth", "wheel_odom")
