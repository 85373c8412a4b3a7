"""Moved to ``snake_energy.record`` (``ros2 run snake_energy record``); ``ros2 run snake_sim record``,
this import name and ``python -m snake_sim.record`` keep working."""
import sys

from snake_description.moved import alias

if __name__ == '__main__':
    sys.exit(alias('snake_sim.record', 'snake_energy.record').main())
alias(__name__, 'snake_energy.record')
