"""rclpy nodes: parameters, topics, services and actions; every computation is in hexapod_ros.core."""

import os
import signal
import sys
import threading
from typing import Any

# One BLAS thread per node process, unless the user chose otherwise: the cell runs many node
# processes on few cores, their matrices are small (gain nothing from threads), and OpenBLAS worker
# threads spin-wait after each call, taking the CPU the servo and the streams need. Set here, before
# any node module imports numpy.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

NODE_EXECUTABLES = ("kinematics_server", "workspace_guard", "joint_driver_sim", "trajectory_planner", "recorder",
                    "tracker_ingester", "calibration")


def _interrupted_while_starting(signum: int, frame: Any) -> None:
    # Ctrl-C while the node process is still importing numpy, scipy and rclpy (seconds on a loaded
    # machine): nothing is open yet, so leave quietly instead of with an import traceback
    sys.stderr.write("interrupted while starting: nothing to close, exiting\n")
    sys.stderr.flush()
    os._exit(0)


#: the compiled kernels each node calls in its servo or message path, loaded at start-up (core.compiled): the
#: first setpoint pays no loading, and a node that calls none (the recorder, the tracker ingester, the console)
#: never imports numba (half a second of its start-up). A kernel not listed loads at its first call.
NODE_KERNELS: dict[str, tuple[str, ...]] = {
    "kinematics_server": ("fk_newton_one", "leg_lengths_tt"),
    "workspace_guard": ("guard_check_one", "fk_newton_one"),
    "joint_driver_sim": ("actuator_step", "actuator_steps", "fk_newton_one", "guard_check_one"),
    "trajectory_planner": ("fk_newton_one", "guard_check_one"),
    "calibration": ("guard_check_one", "fk_newton_one"),
}

_executable = os.path.basename(sys.argv[0])
if _executable in NODE_EXECUTABLES and threading.current_thread() is threading.main_thread():
    signal.signal(signal.SIGINT, _interrupted_while_starting)
    if NODE_KERNELS.get(_executable):
        # load the node's kernels from numba's cache now, while Ctrl-C still means "leave quietly": an
        # interrupt inside numba's loading (about a second) would otherwise end the node with a traceback
        from hexapod_ros.core import compiled as _compiled

        _compiled.warm_up(*NODE_KERNELS[_executable])


def startup_done() -> None:
    """From here on Ctrl-C is the node's clean shutdown (KeyboardInterrupt, rclpy's handler)."""
    if signal.getsignal(signal.SIGINT) is _interrupted_while_starting:
        signal.signal(signal.SIGINT, signal.default_int_handler)
