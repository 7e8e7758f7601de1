"""Arm models, kinematics, MJCF assets and inverse kinematics."""
