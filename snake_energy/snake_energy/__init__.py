"""Energy and locomotion figures of the snake: one definition for simulation and robot."""
