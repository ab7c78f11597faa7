"""``--controller c``: the robot's side in gcc-compiled integer C, in closed loop with the float plant.

With the motor plant and encoder feedback (the robot's own configuration: ``ball``, and
``--plant motor --feedback encoders``) the robot's side is the **firmware** itself, its
host build linked into the SIL library (pyruntime/sil/sil_loop.c, firmware/src/
fw_host_api.h): the motion controller and the two axis controllers, each running its
application code unchanged, joined by the axis link's real frames.  Per current period
the plant's wheel angles become the free-running 16-bit encoder counters and its
armature currents the ADC counts; one tick of the three controllers; the axes' PWM duty x
V_bus drives the plant.  The PC's commands (SET_MODE when the mode changes, the set-point
every motion period: Lyapunov, computed torque on the caster point, or SET_MODE 3, the
front point ``ball`` pushes with) go in as frames through the firmware's serial receive
path; its telemetry is read back (pose, speeds, torque, currents) for the log.  Each run
has its own firmware instance (wmr_fw_create), so a batch runs in threads.

With the ideal (torque) plant or true-state feedback (the paper's figures) there are no
currents for the axes to regulate and no state the firmware could read, so the loop calls
the generated laws directly in the firmware's order of operations: encoder counts ->
``wmr_odometry`` and a count-difference speed estimate (or the true state, rounded into
the laws' formats) -> ``wmr_lyapunov`` / ``wmr_computed_torque`` -> the torque, or with
the motor plant ``wmr_torque_to_current`` -> per current period ADC -> ``wmr_current_loop``
-> duty x V_bus.

The plant (rigid body + motors) and the ball stay float: their step is the same CasADi
expression the float simulator uses, emitted as C.  A whole run (or a whole hold between
two vision frames) is one C call.  The PC side (behaviour, vision, ball filter, output
points for the stage decisions) stays float, as on the real system, where it runs on the
PC of fig. 13: this controller inherits the float output points.

Sensors (board file): encoders ``floor(theta x counts/rad)``, counts = lines x quadrature x
gear per wheel turn; current: Hall sensor + ADC, ``adc = clip(round(zero + i x
counts_per_amp), 0, 2^bits - 1)``.  Unit conversions use only the manifest's formats.
"""

from __future__ import annotations

from pathlib import Path

from pyruntime.board import Board, load_board
from pyruntime.controllers import FloatController
from pyruntime.interfaces import MotionRunner
from pyruntime.sil.build import SilError, build_library, c_dir_default, check_header
from pyruntime.sil.runner import CChunkRunner, SilLib, firmware_in_loop, make_params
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
        if firmware_in_loop(plant.kind, feedback) and load_board(self.board.path) != self.board:
            raise SilError(f"{self.board.path}: the firmware in the loop is configured from this "
                           "board file, and the board given differs from it")
        lib = self.library(plant.kind, world)
        P = make_params(lib, self.twins, self.board, plant.kind, feedback)
        return CChunkRunner(lib, P, self.twins.layouts.state(plant.n), batch, log_every)
