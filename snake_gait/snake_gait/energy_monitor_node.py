"""Moved to ``snake_energy.energy_monitor_node`` (``ros2 run snake_energy energy_monitor``);
``ros2 run snake_gait energy_monitor`` and this import name keep working."""
from snake_description.moved import alias

alias(__name__, 'snake_energy.energy_monitor_node')
