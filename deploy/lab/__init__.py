"""The real lab: its zenoh configuration, certificates and access control, and the ROS 2 bridge
to TurtleBot3 drivers.
"""
