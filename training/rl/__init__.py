"""Model-free reinforcement learning on the environments (training/envs): Stable-Baselines3's
PPO and SAC, and RLlib's PPO on Ray, with checkpoints a killed run resumes from and the
learned actor exported as a policy file that deploy flies (docs/usage.md, ``mpcgps rl``).

``config`` is the run's frozen record (no heavy imports: the command line builds it),
``sb3`` and ``rllib`` train, ``export`` writes ``policy.onnx``, ``cli`` is ``mpcgps rl``.
"""
