"""Pure rules of the ROS graph: who owns which key, node settings, the launch plan, input
validation and watchdogs, health, lockstep pairing."""

#: What the controllers may close the loop on (``launch_plan``, ``wmr bringup --feedback``):
#: sim_plant's truth, or the wheel odometry. Here, so the command line has it without imports.
FEEDBACK = ("truth", "wheel_odom")
