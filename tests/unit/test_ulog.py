"""The ULog writer's format (flightstack/log/ulog.py), read back by pyulog, PX4's reader."""

from __future__ import annotations

import io
import struct

import numpy as np
from pyulog import ULog

from flightstack.log.ulog import MAGIC, Block, Field, Packer, Topic, UlogWriter

TOPIC = Topic("vehicle_attitude", (Field("uint64_t", "timestamp"), Field("float", "q", 4),
                                   Field("uint8_t", "quat_reset_counter"),
                                   Field("bool", "valid"), Field("int32_t", "n")))
OTHER = Topic("battery_status", (Field("uint64_t", "timestamp"), Field("float", "voltage_v")))


def _block(topics, msg_ids, flags=None):
    """A block whose values are each topic's fields' values in order, topics in order."""
    sources, column = {}, 0
    for topic in topics:
        for f in topic.fields:
            sources[topic.name, f.name] = tuple(range(column, column + f.count))
            column += f.count
    return Block(topics, msg_ids, sources, flags or (0,) * len(topics))


def _write(path, steps=3, fail_at=()):
    """A log of both topics, ``steps`` steps 50 ms apart; the writes of the steps in
    ``fail_at`` fail as on a full disk."""
    with open(path, "wb") as file:
        writer = UlogWriter(_Failing(file, fail_at))
        writer.begin(1_000, {"sys_name": "mpcgps", "time_ref_utc": 0},
                     [("MPC_XY_VEL_MAX", 12.0, False), ("COM_RC_IN_MODE", 4, True)],
                     (TOPIC, OTHER))
        block = _block((TOPIC, OTHER), (writer.msg_ids[TOPIC.name], writer.msg_ids[OTHER.name]))
        for k in range(steps):
            t_us = 1_000 + 50_000 * k
            writer.data(block.encode(np.array([[t_us, 1.0, 0.0, 0.0, -0.25 * k, k, 1, -7 * k,
                                                t_us, 12.5 - k]]), np.ones((1, 1), bool), 1))
            if k == 1:
                writer.text(6, t_us, "Takeoff detected")
                writer.parameter("MPC_XY_VEL_MAX", 8.5, False)
            writer.flush(t_us)
        writer.close()
    return path


class _Failing:
    """A file whose writes raise OSError (ENOSPC) on the steps listed."""

    def __init__(self, file, fail_at):
        self.file, self.fail_at, self.writes = file, set(fail_at), 0

    def write(self, data):
        self.writes += 1
        if self.writes - 2 in self.fail_at:  # write 1 is the definitions, 2 step 0, ...
            raise OSError(28, "No space left on device")
        return self.file.write(data)

    def flush(self):
        self.file.flush()

    def close(self):
        self.file.close()


def test_header_is_px4s_magic_version_and_start_time(tmp_path):
    data = _write(tmp_path / "a.ulg").read_bytes()
    assert data[:7] == MAGIC == b"ULog\x01\x12\x35"
    assert data[7] == 1 and struct.unpack("<Q", data[8:16])[0] == 1_000
    size, kind = struct.unpack("<HB", data[16:19])
    assert (size, chr(kind)) == (40, "B")
    size, kind = struct.unpack("<HB", data[59:62])
    assert chr(kind) == "F"
    assert data[62:62 + size] == (b"vehicle_attitude:uint64_t timestamp;float[4] q;"
                                  b"uint8_t quat_reset_counter;bool valid;int32_t n;")


def test_data_round_trips_through_pyulog(tmp_path):
    log = ULog(str(_write(tmp_path / "a.ulg")))
    att = log.get_dataset("vehicle_attitude").data
    assert list(att["timestamp"]) == [1_000, 51_000, 101_000]
    assert list(att["q[3]"]) == [0.0, -0.25, -0.5] and list(att["q[0]"]) == [1.0] * 3
    assert list(att["quat_reset_counter"]) == [0, 1, 2] and list(att["n"]) == [0, -7, -14]
    assert list(log.get_dataset("battery_status").data["voltage_v"]) == [12.5, 11.5, 10.5]
    assert log.msg_info_dict["sys_name"] == "mpcgps"
    assert log.initial_parameters == {"MPC_XY_VEL_MAX": 12.0, "COM_RC_IN_MODE": 4}
    assert isinstance(log.initial_parameters["COM_RC_IN_MODE"], int)
    assert log.changed_parameters == [(51_000, "MPC_XY_VEL_MAX", 8.5)]
    [text] = log.logged_messages
    assert (text.log_level, text.timestamp, text.message) == (6, 51_000, "Takeoff detected")
    assert not log.file_corruption and not log.dropouts


def test_a_failed_write_becomes_a_dropout(tmp_path):
    log = ULog(str(_write(tmp_path / "a.ulg", steps=5, fail_at=(1, 2))))
    assert list(log.get_dataset("vehicle_attitude").data["timestamp"]) == [1_000, 151_000,
                                                                         201_000]
    assert [d.duration for d in log.dropouts] == [100]


def test_a_file_cut_mid_message_reads_to_its_last_complete_message(tmp_path):
    data = _write(tmp_path / "a.ulg").read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[:-5])  # inside the last battery_status
    log = ULog(str(cut))
    assert list(log.get_dataset("vehicle_attitude").data["timestamp"]) == [1_000, 51_000,
                                                                         101_000]
    assert list(log.get_dataset("battery_status").data["timestamp"]) == [1_000, 51_000]


def test_the_block_encodes_what_pyulog_reads_back_from_memory():
    file = io.BytesIO()
    writer = UlogWriter(file)
    writer.begin(0, {}, [], (OTHER,))
    writer.data(_block((OTHER,), (0,)).encode(np.array([[7.0, 3.25]]), np.ones((1, 1), bool),
                                                  1))
    writer.flush(7)
    file.seek(0)
    data = ULog(file).get_dataset("battery_status").data
    assert (data["timestamp"][0], data["voltage_v"][0]) == (7, 3.25)


def test_a_batch_of_steps_keeps_each_steps_topics_whose_flag_is_set():
    """Steps encoded at once: per step, the topics logged by their flag, step by step, and
    constants from the template; a Packer's message between batches reads back too."""
    file = io.BytesIO()
    writer = UlogWriter(file)
    event = Topic("vehicle_command", (Field("uint64_t", "timestamp"), Field("double", "param5"),
                                      Field("uint32_t", "command"), Field("int8_t", "n"),
                                      Field("bool", "from_external")))
    writer.begin(0, {}, [], (TOPIC, OTHER, event))
    sources = {("vehicle_attitude", "timestamp"): (0,), ("vehicle_attitude", "q"): (1, 2, 3.0, 4.0),
               ("vehicle_attitude", "quat_reset_counter"): (5.0,),
               ("vehicle_attitude", "valid"): (1.0,), ("vehicle_attitude", "n"): (6,),
               ("battery_status", "timestamp"): (0,), ("battery_status", "voltage_v"): (7,)}
    block = Block((TOPIC, OTHER), (0, 1), sources, (0, 1))
    values = np.array([[10.0, 1.0, 0.5, 0.0, 0.0, 0.0, -3.0, 12.5],
                       [20.0, 0.0, 1.0, 0.0, 0.0, 0.0, 4.0, 12.0],
                       [30.0, 1.0, 0.0, 0.0, 0.0, 0.0, 70000.0, 11.5],
                       [40.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 11.0]])  # not among the n
    writer.data(block.encode(values, np.array([[1, 1], [1, 0], [1, 1], [1, 1]], bool), 3))
    writer.data(Packer(event, 2).pack(35, 47.5, 400, -5, True))
    writer.flush(35)
    file.seek(0)
    log = ULog(file)
    att = log.get_dataset("vehicle_attitude").data
    assert list(att["timestamp"]) == [10, 20, 30] and list(att["q[2]"]) == [3.0] * 3
    assert list(att["q[1]"]) == [0.5, 1.0, 0.0] and list(att["quat_reset_counter"]) == [5] * 3
    assert list(att["n"]) == [-3, 4, 70000] and list(att["valid"]) == [1] * 3
    battery = log.get_dataset("battery_status").data
    assert list(battery["timestamp"]) == [10, 30] and list(battery["voltage_v"]) == [12.5, 11.5]
    command = log.get_dataset("vehicle_command").data
    assert (command["timestamp"][0], command["param5"][0], command["command"][0],
            command["n"][0], command["from_external"][0]) == (35, 47.5, 400, -5, 1)
    assert not log.file_corruption
