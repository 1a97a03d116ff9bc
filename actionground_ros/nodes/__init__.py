"""Thin rclpy nodes over the core library."""
