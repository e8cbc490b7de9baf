"""Thin rclpy layer: conversions, parameters, markers and the GPINetNode (imports rclpy)."""
