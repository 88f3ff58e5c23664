"""annvs_rclpy: the node plumbing on rclpy, none of the servo's logic.

A process's environment (``environment.setup``, called where a process starts), its spin
(``spin``), the clock and threads a node reads (``threads``), the graph (``graph``), ROS
parameters from a ``Param`` schema (``rosparams``), rate-limited logs (``throttle``), the
one module touching rclpy's private API (``rclpy_internals``), isolated graphs and child
processes (``launch``) and the Fast DDS profile (``fastdds.xml``).
"""
