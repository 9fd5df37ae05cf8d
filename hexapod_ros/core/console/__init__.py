"""The operator console's mathematics and bookkeeping (no ROS): jogging, signals, access, the view."""
