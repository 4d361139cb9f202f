"""The live view: the run rendered in meshcat as it is computed, paced to real time × speed.

The viewer never stops the run: if the meshcat server stops answering (its socket has a
timeout, :meth:`~.server.LoopbackServer.visualizer`), the view stops drawing, says why in
:attr:`LiveView.failure`, and the run goes on at full speed.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import zmq

from .scene import TaskScene

FPS = 30


class LiveView:
    """Updates a drawn :class:`TaskScene` during a simulation (``simulate(on_tick=...)``).

    Args:
        scene: The scene, already drawn into ``vis``.
        vis: A meshcat visualizer connected to a (loopback) server.
        speed: Simulated seconds per wall second (1: real time).
        fps: Redraws per simulated second.
    """

    def __init__(self, scene: TaskScene, vis: Any, speed: float = 1.0, fps: int = FPS) -> None:
        if not speed > 0:
            from ..errors import ConstrainedControlError

            raise ConstrainedControlError(f"--speed must be > 0, got {speed}")
        self.scene, self.vis, self.speed = scene, vis, speed
        self.period = 1.0 / fps
        self._next = 0.0
        self._wall0: float | None = None
        self.frames = 0
        self.failure: str | None = None

    def __call__(self, t: float, q: np.ndarray, lam: np.ndarray, lam_d: np.ndarray) -> None:
        """One control tick: redraw when a frame is due, then wait for the wall clock."""
        if self.failure is not None or t + 1e-12 < self._next:
            return
        if self._wall0 is None:
            self._wall0 = time.perf_counter() - t / self.speed
        self._next = t + self.period
        try:
            self.scene.show(self.vis, q, lam, lam_d)
            self.scene.extend_trace(self.vis, q)
        except zmq.ZMQError as exc:
            self.failure = (
                f"the live viewer stopped drawing at t = {t:.3f} s: the meshcat server did not "
                f"answer ({exc}); the run went on without it"
            )
            return
        self.frames += 1
        lag = self._wall0 + t / self.speed - time.perf_counter()
        if lag > 0:
            time.sleep(lag)


__all__ = [
    "FPS",
    "LiveView",
]
