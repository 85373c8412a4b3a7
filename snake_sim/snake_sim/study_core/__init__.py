"""ROS-free energy study: rollout cases, cached parallel sweeps, the gait optimiser, gait maps.

Everything here is NumPy/SciPy (Dask only when a scheduler address is given);
``snake_sim.study`` is the thin command-line front over it.
"""
