"""The foundation: parameters with units and bounds, wheel pairs, ROS naming rules, the compiled-
block decorator and the one stop mechanism."""
