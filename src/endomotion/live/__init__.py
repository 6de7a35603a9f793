"""Live use: frame sources (files, devices, streams, image folders, ROS bags) and ROS 2 bag output."""

__all__ = []
