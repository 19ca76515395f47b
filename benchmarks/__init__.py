"""The project's benchmarks: ``python -m benchmarks [--quick] [--json PATH]`` from the repo root.

Two parts (DESIGN §6 ``mpcgps bench``):

- ``benchmarks.inprocess``: the vehicle's per-step work without MAVLink (Vehicle.step,
  Sensors.sample, SitlServer.tick) and the controllers' model (model_step and its Jacobians);
- ``benchmarks.closed_loop``: the real vehicle process in lockstep over loopback UDP against a
  minimal hover controller process (``benchmarks.hover_controller``).

Every figure is the median (with p10 and p90) over repeated measurements within one run; the
table is printed and written as JSON to ``benchmarks/results/`` (gitignored).
"""
