"""Serpenoid gait generation for the snake robot."""
from snake_description.node_runner import catch_stop_signals_early

# First code an executable of this package runs: a Ctrl-C while it imports is a stop.
catch_stop_signals_early('gait_node', 'energy_monitor')
