"""``--controller c``: the generated fixed-point C laws in closed loop with the float plant.

Per motion period the robot's side of fig. 14 runs as gcc-compiled integer code
(pyruntime/sil/sil_loop.c): encoder counts -> ``wmr_odometry`` and a count-difference
speed estimate -> ``wmr_lyapunov`` / ``wmr_computed_torque`` -> ``wmr_torque_to_current``
-> at every current period an ADC sample of the motor current -> ``wmr_current_loop`` ->
duty x V_bus.  The plant (rigid body + motors) and the ball stay float: their step is the
same CasADi expression the float simulator uses, emitted as C.  A whole run (or a whole
hold between two vision frames) is one C call.

The PC side (behaviour, vision, ball filter, output points for the stage decisions) stays
float, as on the real system, where it runs on the PC of fig. 13: this controller inherits
the float output points.

Why the generated laws are called directly and not the firmware's motion loop
(firmware/src/fw_host_api.h ``wmr_fw_motion_step_io``): the firmware has modes Lyapunov
and computed torque on the *caster* point only, while ``ball`` pushes with the front point
(pyruntime/README.md); and its host build keeps one global instance per process.
sil_loop.c follows the firmware's order of operations.

Sensors (board file): encoders ``floor(theta x counts/rad)``, counts = lines x quadrature x
gear per wheel turn; current: Hall sensor + ADC, ``adc = clip(round(zero + i x
counts_per_amp), 0, 2^bits - 1)``.  Unit conversions use only the manifest's formats.
"""

from __future__ import annotations

from pathlib import Path

from pyruntime.board import Board
from pyruntime.controllers import FloatController
from pyruntime.interfaces import MotionRunner
from pyruntime.sil.build import SilError, build_library, c_dir_default, check_header
from pyruntime.sil.runner import CChunkRunner, SilLib, make_params
from pyruntime.twins import GeneratedMissingError, Twins
from wmrio.contract import ContractError, load_manifest


class CController(FloatController):
    """The laws run in the C loop; this object is also the PC's (float) view."""

    name = "c"

    def __init__(self, twins: Twins, board: Board, c_dir: Path | None = None,
                 build_dir: Path | None = None):
        super().__init__(twins)
        self.c_dir = Path(c_dir) if c_dir else c_dir_default(twins)
        self.build_dir = build_dir
        self.board = board
        try:
            self.manifest = load_manifest(self.c_dir)
            self.manifest.check_against(twins.contract)
        except ContractError as e:
            raise GeneratedMissingError(str(e)) from None
        check_header(self.manifest, self.c_dir)

    def library(self, plant: str, world=None) -> SilLib:
        so = build_library(self.twins, self.manifest, plant, world, self.c_dir, self.build_dir,
                           Path(self.board.path))
        return SilLib(so, self.manifest, self.twins.layouts)

    def motion_runner(self, plant, feedback: str, board=None, world=None, batch: int = 1,
                      log_every: int = 1, modes: tuple | None = None,
                      varying_chunks: bool = False) -> MotionRunner:
        """The C loop (all modes; one call per run or hold). The board is this
        controller's (the sensors the C quantises with)."""
        if board is not None and board != self.board:
            raise SilError("the SIL loop was set up for another board file")
        lib = self.library(plant.kind, world)
        P = make_params(lib, self.twins, self.board, plant.kind, feedback)
        return CChunkRunner(lib, P, self.twins.layouts.state(plant.n), batch, log_every)
