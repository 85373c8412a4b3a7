"""The simulator's cumulative energy integrals as a bag holds them (ROS-free): means over
any window from two interpolated samples, across the sim's restarts.
"""
from __future__ import annotations

import dataclasses

import numpy as np

from ..core.energy_ledger import window_means

# Cumulative energy integrals of the sim node's status (snake_energy.core.energy_ledger):
# integral of P_in (J), of the friction dissipation P_L (J) and of K_E (J*s).
SIM_LEDGER_KEYS = ('input_energy_J', 'dissipated_energy_J', 'kinetic_energy_integral_Js')


@dataclasses.dataclass(frozen=True)
class SimEnergyLedger:
    """The sim's cumulative energy integrals (:data:`SIM_LEDGER_KEYS`) at t_ns (K,).

    input_energy J, dissipated_energy J, kinetic_energy_integral J*s: (K,),
    in arrival order.  They restart from 0 when the sim restarts.
    """
    source: str            # where in the bag: '/diagnostics [<status name>]'
    t_ns: np.ndarray
    input_energy: np.ndarray
    dissipated_energy: np.ndarray
    kinetic_energy_integral: np.ndarray

    def shifted(self, ns: int) -> SimEnergyLedger:
        return dataclasses.replace(self, t_ns=self.t_ns + ns)

    def window_means(self, start_ns: int, end_ns: int) -> tuple | None:
        """(mean P_in W, mean P_L W, mean K_E J, covered s) over [start_ns, end_ns].

        From the integrals interpolated linearly at the window ends
        (:func:`snake_energy.core.energy_ledger.window_means`), within the run
        between two sim restarts that overlaps the window most; a window the
        samples do not cover is cut to the part they cover (``covered``).
        None if nothing of it is covered.
        """
        restarts = np.flatnonzero((np.diff(self.t_ns) <= 0)
                                  | (np.diff(self.dissipated_energy) < 0)
                                  | (np.diff(self.kinetic_energy_integral) < 0)) + 1
        bounds = [0, *restarts.tolist(), len(self.t_ns)]
        runs = [slice(a, b) for a, b in zip(bounds[:-1], bounds[1:]) if b - a >= 2]

        def overlap_ns(run):
            return min(end_ns, self.t_ns[run][-1]) - max(start_ns, self.t_ns[run][0])

        run = max(runs, key=overlap_ns, default=None)
        if run is None or not overlap_ns(run) > 0:
            return None
        # Seconds from the window start: float epoch seconds would lose ~0.2 us.
        rows = np.column_stack(((self.t_ns[run] - start_ns) * 1e-9, self.input_energy[run],
                                self.dissipated_energy[run], self.kinetic_energy_integral[run]))
        return (*window_means(rows, 0.0, (end_ns - start_ns) * 1e-9), overlap_ns(run) * 1e-9)
