"""Moved to ``snake_energy.bags``; ``snake_sim.bags`` and its submodules keep working."""
from snake_description.moved import alias

alias(__name__, 'snake_energy.bags',
      ('plots', 'reader', 'recover', 'report', 'segments', 'series', 'writer'))
