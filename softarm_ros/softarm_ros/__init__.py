"""rclpy plumbing shared by softarm's nodes (executors that work around rclpy 7.1 bugs)."""
