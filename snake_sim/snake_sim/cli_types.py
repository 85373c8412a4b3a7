"""Moved to ``snake_description.cli_types``; this import name keeps working (same module object)."""
from snake_description.moved import alias

alias(__name__, 'snake_description.cli_types')
