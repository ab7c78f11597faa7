"""What the scenario runners call on a controller, and on the motion loop it provides.

A ``Controller`` (float: the CasADi twins; c: the fixed-point C in a compiled loop; later
pil: the PIC simulator) gives the PC's view of the robot (its output points, for the
behaviour's decisions) and a ``MotionRunner``: the robot's side, run for n motion periods
at a time with a held set-point. The runners never ask which kind they were given.
"""

from __future__ import annotations

from abc import ABC, abstractmethod

import numpy as np

#: The controlled points of computed torque (eqs. 15-16): the paper's caster pivot, l3
#: behind the axle, or its mirror l3 ahead (see twins.mirror_state).
POINTS = ("caster", "front")


class MotionRunner(ABC):
    """n motion periods with a held set-point: ``run(S, sp, n) -> (S_end, log)``.

    S is the loop state (``Layouts.state``), sp the set-point and each log column the
    ``log`` layout (pyruntime/layout.py); with a batch, the last axis runs over the runs.
    """

    #: True when a whole run is best one call (the compiled C loop), False when the
    #: caller should cut it into chunks of a length it keeps (the CasADi loop caches per n).
    whole_run: bool = False
    L = None        # the state layout (Packed)
    #: set by the caller of a whole run: called with the fraction of the call's periods
    #: (over all its runs) just done, for a progress bar; None when nobody watches
    progress = None

    def prepare(self, n: int) -> None:
        """Get ready for chunks of n periods (compile); optional."""

    @abstractmethod
    def run(self, S0, sp, n: int) -> tuple[np.ndarray, np.ndarray]:
        """Run n motion periods from S0 with sp held; the end state and the log."""

    def close(self) -> None:
        """Release what the runner holds (C handles); optional."""


class Controller(ABC):
    """A controller kind, as the scenario runners see it."""

    name: str = ""

    @abstractmethod
    def check_points(self, points) -> None:
        """Raise (one line) if an output point cannot be used with this robot."""

    @abstractmethod
    def output_point(self, x, point: str = "caster") -> np.ndarray:
        """The controlled point for a state estimate (the PC's float view)."""

    @abstractmethod
    def motion_runner(self, plant, feedback: str, board, world=None, batch: int = 1,
                      log_every: int = 1, modes: tuple | None = None,
                      varying_chunks: bool = False) -> MotionRunner:
        """The robot's motion loop for a plant, a feedback, a board's sensors and a world.

        ``modes``: the laws the set-point may select (None: all); ``varying_chunks``:
        the caller will run chunks of many different lengths (the ball scenarios)."""
