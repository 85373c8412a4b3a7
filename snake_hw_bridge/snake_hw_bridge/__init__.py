"""CAN bridge to the nine servo modules."""
