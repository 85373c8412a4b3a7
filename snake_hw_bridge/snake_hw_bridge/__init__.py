"""CAN bridge to the nine servo modules."""
from snake_description.node_runner import catch_stop_signals_early

# First code an executable of this package runs: a Ctrl-C while it imports is a stop.
catch_stop_signals_early('bridge_node', 'module_emulator', 'bridge_loopback')
