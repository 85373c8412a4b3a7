"""Serpenoid gait generation for the snake robot."""
