"""Readers and writers: ROS 1/2 bags, CARMEN logs, map_server maps, all returning one log type."""
