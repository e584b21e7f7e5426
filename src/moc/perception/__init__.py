"""Perception: object proposals, instance detection, registration and grasp proposals."""
