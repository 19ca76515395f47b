"""The policy step's targets: the controllers' means at the rollouts' states, or at the
velocity the policy observed ([policy] targets_at_observed_velocity)."""

import numpy as np

from groundstation.rollout import Rollout
from training.config import config_from_toml
from training.gps import Trainer
from training.runfolder import RunFolder


def test_targets_at_observed_velocity_put_the_sensed_velocity_into_the_state(tmp_path):
    n = 5
    rng = np.random.default_rng(0)
    x = rng.normal(size=(n, 13))
    o = rng.normal(size=(n, 41))
    rollout = Rollout(t=np.arange(n) * 0.05, x=x, o=o, u=np.full((n, 4), 800.0),
                      K=np.zeros((n, 4, 13)), k=np.zeros((n, 4)),
                      Quu=np.tile(np.eye(4), (n, 1, 1)), fallback=np.zeros(n, bool))
    for flag, expected_v in ((False, x[:, 3:6]), (True, o[:, 30:33])):
        config = config_from_toml("conditions = 2\n[policy]\n"
                                  f"targets_at_observed_velocity = {str(flag).lower()}\n")
        states = Trainer(config, RunFolder(tmp_path, config))._target_states(rollout)
        np.testing.assert_array_equal(states[:, 3:6], expected_v)
        np.testing.assert_array_equal(np.delete(states, [3, 4, 5], axis=1),
                                      np.delete(x, [3, 4, 5], axis=1))
