"""Bring-up of the snake stack: the node lists, the pip-only starter and launch files."""
