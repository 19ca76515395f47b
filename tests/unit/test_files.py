"""Files written whole: atomic, and readable by others as open() would leave them."""

import os
import stat

import pytest

from flightstack.core.files import FILE_MODE, atomic_write


def test_a_written_file_has_the_mode_open_would_give_it(tmp_path):
    plain = tmp_path / "plain"
    plain.write_bytes(b"x")
    written = atomic_write(tmp_path / "sub" / "policy.onnx", lambda f: f.write(b"onnx"))
    assert written.read_bytes() == b"onnx"
    assert stat.S_IMODE(written.stat().st_mode) == stat.S_IMODE(plain.stat().st_mode) == FILE_MODE


def test_a_failed_write_leaves_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "config.toml"
    atomic_write(path, lambda f: f.write(b"old"))

    def fail(f):
        f.write(b"half")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        atomic_write(path, fail)
    assert path.read_bytes() == b"old" and os.listdir(tmp_path) == ["config.toml"]
