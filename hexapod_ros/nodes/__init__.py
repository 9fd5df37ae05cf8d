"""rclpy nodes: parameters, topics, services and actions; every computation is in hexapod_ros.core."""

import os

# One BLAS thread per node process, unless the user chose otherwise: the cell runs many node
# processes on few cores, their matrices are small (gain nothing from threads), and OpenBLAS worker
# threads spin-wait after each call, taking the CPU the servo and the streams need. Set here, before
# any node module imports numpy.
for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
