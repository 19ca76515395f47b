"""Guided policy search (paper Algorithm 2): train the sensor-only policy, export it to ONNX.

Importing the package first (``mpcgps train``, ``python -m training``) limits BLAS to one
thread before numpy loads it: the trainer shares the machine with its vehicle and worker
processes, where more BLAS threads than cores slow the GMM fit many times over
(docs/decisions.md §24).
"""

import os

for _name in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_name, "1")
