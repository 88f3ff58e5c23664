"""annvs_msgs_py: the interface contract between the annvs nodes, in code.

Topic names, QoS profiles, frames, joint names, the status codes, the feature frame, every
default, and validated numpy <-> message conversions (CDR included). Importing it changes
nothing in the process: the node plumbing (the environment a ROS process needs, spin, clocks,
parameters) is ``annvs_rclpy``'s.
"""
