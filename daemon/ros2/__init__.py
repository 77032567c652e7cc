"""ROS 2 over Zenoh, the pure part (no zenoh import): CDR messages and Zenoh key formats.

* :mod:`daemon.ros2.cdr`: the project's messages to and from the ROS 2 message types
  (``sensor_msgs/msg/LaserScan``, ``nav_msgs/msg/Odometry``, ``tf2_msgs/msg/TFMessage``,
  ``geometry_msgs/msg/Twist``, ``geometry_msgs/msg/WrenchStamped``,
  ``diagnostic_msgs/msg/DiagnosticArray``), serialised as CDR by ``rosbags``.
* :mod:`daemon.ros2.keys`: where a ROS topic lives on Zenoh, for the two ways ROS 2 meets Zenoh:
  zenoh-bridge-ros2dds (key = topic name) and rmw_zenoh (typed key, liveliness tokens,
  attachment).  See docs/ros2.md.
"""
