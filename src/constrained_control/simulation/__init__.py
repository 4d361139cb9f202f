"""Simulation support: the truth plant a controller is run against.

:mod:`~constrained_control.simulation.perturb` writes the truth plant's model: a URDF whose
inertial parameters differ from the nominal one (random draws in an uncertainty box, explicit
overrides, an unknown payload), so every run can be replayed from the file it wrote.
"""

__all__: list[str] = []
