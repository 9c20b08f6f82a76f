"""ROS 2 adapters: one module per executable, each a thin layer over the ROS-free core."""
