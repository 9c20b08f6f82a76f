"""Pure rules of the ROS graph: who owns which key, node settings, the launch plan, input
validation and watchdogs, health, lockstep pairing."""
