"""rclpy plumbing shared by softarm's nodes: an executor and an action client that work around
rclpy 7.1 bugs, and the spin loop every node uses."""
