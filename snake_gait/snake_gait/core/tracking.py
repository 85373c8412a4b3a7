"""Moved to ``snake_energy.core.tracking``; this import name keeps working (same module object)."""
from snake_description.moved import alias

alias(__name__, 'snake_energy.core.tracking')
