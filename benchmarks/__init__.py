"""The project's benchmarks: ``python -m benchmarks [--quick] [--json PATH]`` from the repo root.

- ``benchmarks.inprocess``: the vehicle's per-step work without MAVLink (Vehicle.step,
  Sensors.sample, SitlServer.tick, the API frame's telemetry), the hover controller's work, and
  the controllers' model (model_step, model_step_jacobians, dynamics.jacobian);
- ``benchmarks.pingpong``: a bare UDP round trip between two processes, the floor of a step;
- ``benchmarks.closed_loop``: the real vehicle process in lockstep over loopback UDP against a
  minimal hover controller process (``benchmarks.hover_controller``), GCS telemetry drained;
- ``benchmarks.mpc``: the MPC solve in the loop and offline iLQG; ``benchmarks.deploy``: the
  onboard policy call, onnxruntime, torch and numpy, the deploy loop, the MPC / policy ratio;
  ``benchmarks.training``: the paper-size training run by phase; ``benchmarks.coldstart``: the
  kernels compiled from an empty numba cache; ``benchmarks.firsthour``: the README's two
  commands in a fresh clone.

Every figure is the median (with p10 and p90) over repeated measurements within one run, plus
ratios between figures; the table is printed and written as JSON, with the machine's
description and load, to ``benchmarks/results/<name>.json`` (gitignored); ``mpcgps results add``
stores one for docs/results.md. ``--quick`` shortens every measurement (a smoke test).
``training``, ``coldstart`` and ``firsthour`` run only when named. Diagnosis:
``--profile-vehicle FILE`` runs the vehicle under cProfile, ``--vehicle-arg=--spin-us=0``
passes options to it.
"""

import training as _one_blas_thread  # noqa: E402, F401 - before numpy, as mpcgps train runs
