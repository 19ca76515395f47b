"""Guided policy search (paper Algorithm 2): train the sensor-only policy, export it to ONNX.

Importing the package first (``mpcgps train``, ``python -m training``) limits BLAS to one
thread before numpy loads it: the trainer shares the machine with its vehicle and worker
processes, and two BLAS threads on a busy 2-core machine made the GMM fit up to 10x slower
(measured: 0.6-7.3 s against 0.7 s for the same update).
"""

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
