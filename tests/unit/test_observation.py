"""The observation builder agrees between the simulator frame and the onboard MAVLink messages."""

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from flightstack.core import messages
from flightstack.core.layout import OBSERVATION, OBSERVATION_WITH_RANGE
from flightstack.core.observation import (
    build_observation,
    observation_from_frame,
    observation_from_messages,
)
from flightstack.server import SitlConfig, SitlServer


def _wire(msg):
    """Pack and parse a message as the deploy process would receive it."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    return mav.parse_buffer(msg.pack(mav))[0]


@pytest.mark.parametrize("yaw_deg", [0.0, 40.0, -70.0])
def test_frame_and_messages_give_the_same_observation(yaw_deg):
    cfg = SitlConfig(log_dir=None, gcs_local_port=0, gcs_remote_port=0, api_local_port=0,
                     api_remote_port=0, seed=3)  # ports the OS picks; nothing sent
    with SitlServer(cfg) as server:
        assert server.reset_episode([3.2, 0.4, -1.5], math.radians(yaw_deg), [1.0, 0.2, 0.0]) == ""
        assert server.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1).reason == ""
        for _ in range(3):
            server.tick()
        record = server.status_record()
        from_frame = observation_from_frame(server.frame)
        with_range = observation_from_frame(server.frame, OBSERVATION_WITH_RANGE)
        msgs = {name: _wire(messages.build(name, record))
                for name in OBSERVATION_WITH_RANGE.sources}
    from_wire = observation_from_messages(msgs["OBSTACLE_DISTANCE"],
                                          msgs["VISION_SPEED_ESTIMATE"],
                                          msgs["ATTITUDE_QUATERNION"])
    with_range_wire = observation_from_messages(*(msgs[n] for n in OBSERVATION_WITH_RANGE.sources))
    assert from_frame.shape == from_wire.shape == (40,)
    # The longer layout is the paper's and then the downward range, in whole centimetres.
    assert with_range.shape == with_range_wire.shape == (41,)
    np.testing.assert_array_equal(with_range[:40], from_frame)
    np.testing.assert_array_equal(with_range_wire[:40], from_wire)
    assert with_range[40] == with_range_wire[40] == pytest.approx(1.5, abs=0.1)
    # Ranges travel in whole centimetres, the rest as float32.
    assert np.max(np.abs(from_frame[OBSERVATION.ranges] - from_wire[OBSERVATION.ranges])) <= 0.005
    assert np.allclose(from_frame[30:], from_wire[30:], atol=1e-6)
    assert from_wire[OBSERVATION.q_wxyz][0] >= 0
    hits = from_frame[OBSERVATION.ranges] < 5.0
    assert hits.any(), "the cylinder ahead must show in the laser fan"


def test_builder_canonical_sign_and_clipping():
    q = np.array([-0.5, 0.5, -0.5, 0.5])
    o = build_observation(np.r_[np.full(29, 7.0), -1.0], [1, 2, 3], q, [0.1, 0.2, 0.3])
    assert list(o[OBSERVATION.q_wxyz]) == [0.5, -0.5, 0.5, -0.5]
    assert o[0] == 5.0 and o[29] == 0.0
    assert list(o[OBSERVATION.v_ned]) == [1, 2, 3]
    assert len(OBSERVATION.names) == 40 and OBSERVATION.names[30] == "v_n_m_s"
    with pytest.raises(ValueError, match="30 ranges"):
        build_observation(np.ones(29), [0, 0, 0], q, [0, 0, 0])
    assert math.isclose(float(np.linalg.norm(o[OBSERVATION.q_wxyz])), 1.0)
