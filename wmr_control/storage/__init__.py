"""Files: ROS params files, rosbag2 bags and their storage, serialized messages."""
