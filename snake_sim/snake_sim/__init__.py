"""Snake dynamics simulator."""
