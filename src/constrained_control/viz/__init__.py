"""Seeing it: meshcat scenes of a constrained task, live views and self-contained replays.

- :mod:`~constrained_control.viz.scene`: robot, constraint geometry, desired and actual paths,
  contact-force arrows, camera.
- :mod:`~constrained_control.viz.static`: a serverless meshcat window writing one HTML file.
- :mod:`~constrained_control.viz.server`: a meshcat server bound to 127.0.0.1.
- :mod:`~constrained_control.viz.live`, :mod:`~constrained_control.viz.replay`.
"""

__all__: list[str] = []
