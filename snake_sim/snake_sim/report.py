"""Moved to ``snake_energy.report`` (``ros2 run snake_energy report``); ``ros2 run snake_sim report``,
this import name and ``python -m snake_sim.report`` keep working."""
import sys

from snake_description.moved import alias

if __name__ == '__main__':
    sys.exit(alias('snake_sim.report', 'snake_energy.report').main())
alias(__name__, 'snake_energy.report')
