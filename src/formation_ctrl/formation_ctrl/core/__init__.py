"""The pure core: maths, scenarios, the reference simulator. No rclpy, no messages."""
