"""Rollout files: round trip, atomic write, and clear errors for broken files."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from groundstation import rollout as rollout_module
from groundstation.rollout import Rollout, RolloutMeta


def make_rollout(steps: int = 7, seed: int = 0, **flags) -> Rollout:
    rng = np.random.default_rng(seed)
    meta = RolloutMeta(condition=3, sample=2, iteration=4, model_error="mass", world="forest",
                       cost="surrogate")
    return Rollout.from_steps(
        t=list(0.05 * np.arange(steps) + 12.0), x=list(rng.normal(size=(steps, 13))),
        o=list(rng.uniform(0, 5, size=(steps, 41))),
        u=list(rng.uniform(100, 1100, size=(steps, 4))),
        K=list(rng.normal(size=(steps, 4, 13))), k=list(rng.normal(size=(steps, 4))),
        Quu=[np.eye(4) * (i + 1) for i in range(steps)],
        fallback=[i % 3 == 0 for i in range(steps)], meta=meta, **flags)


def saved_arrays(path) -> dict:
    with np.load(path) as data:
        return {name: data[name] for name in data.files}


def test_save_load_round_trip_keeps_every_field(tmp_path):
    original = make_rollout(crashed=True, complete=True, crash_text="CRASH: obstacle t=3.2 s")
    path = original.save(tmp_path / "runs" / "r.npz")
    loaded = Rollout.load(path)
    for f in dataclasses.fields(Rollout):
        a, b = getattr(original, f.name), getattr(loaded, f.name)
        if isinstance(a, np.ndarray):
            assert a.dtype == b.dtype and np.array_equal(a, b), f.name
        else:
            assert type(a) is type(b) and a == b, f.name
    assert loaded.steps == 7 and loaded.condition == 3 and loaded.world == "forest"


def test_an_empty_rollout_round_trips(tmp_path):
    empty = Rollout.empty(RolloutMeta(), complete=False)
    loaded = Rollout.load(empty.save(tmp_path / "e.npz"))
    assert loaded.steps == 0 and loaded.x.shape == (0, 13) and loaded.K.shape == (0, 4, 13)
    assert loaded.complete is False


def test_save_is_atomic_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    path = tmp_path / "r.npz"
    make_rollout(seed=1).save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"]
    before = path.read_bytes()

    def broken_savez(f, **arrays):
        f.write(b"half a file")
        raise OSError("disk full")

    monkeypatch.setattr(rollout_module.np, "savez", broken_savez)
    with pytest.raises(OSError, match="disk full"):
        make_rollout(seed=2).save(path)
    assert [p.name for p in tmp_path.iterdir()] == ["r.npz"], "temporary file left behind"
    assert path.read_bytes() == before, "a failed save must not touch the existing file"


def test_corrupt_and_truncated_files_name_the_file(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip archive at all")
    with pytest.raises(ValueError, match="garbage.npz"):
        Rollout.load(garbage)
    good = make_rollout().save(tmp_path / "good.npz")
    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(good.read_bytes()[: good.stat().st_size // 2])
    with pytest.raises(ValueError, match="truncated.npz"):
        Rollout.load(truncated)


def test_a_missing_field_is_named(tmp_path):
    arrays = saved_arrays(make_rollout().save(tmp_path / "full.npz"))
    for name in ("Quu", "complete", "format"):
        partial = dict(arrays)
        del partial[name]
        path = tmp_path / f"without_{name}.npz"
        np.savez(path, **partial)
        with pytest.raises(ValueError, match=rf"without_{name}\.npz.*'{name}'"):
            Rollout.load(path)


@pytest.mark.parametrize(("name", "value", "words"), [
    ("x", np.zeros((7, 12)), r"'x' must have shape \(7, 13\)"),
    ("K", np.zeros((6, 4, 13)), r"'K' must have shape \(7, 4, 13\)"),
    ("t", np.zeros((7, 1)), r"'t' must have shape \(T,\)"),
    ("fallback", np.zeros(7), r"'fallback' must be bool"),
    ("crashed", np.asarray("yes"), r"'crashed' must be a scalar bool"),
    ("condition", np.arange(2), r"'condition' must be a scalar int"),
    ("u", np.full((7, 4), np.nan), r"'u' holds non-finite"),
    ("format", np.asarray("other/9"), r"'format' must be 'mpcgps-rollout/1'"),
    ("extra", np.zeros(3), r"unknown field 'extra'"),
])
def test_a_wrong_field_is_named(tmp_path, name, value, words):
    arrays = saved_arrays(make_rollout().save(tmp_path / "full.npz"))
    arrays[name] = value
    path = tmp_path / "bad.npz"
    np.savez(path, **arrays)
    with pytest.raises(ValueError, match=rf"bad\.npz: .*{words}"):
        Rollout.load(path)


def test_constructing_an_inconsistent_rollout_fails():
    good = make_rollout()
    with pytest.raises(ValueError, match="'o' must have shape"):
        dataclasses.replace(good, o=good.o[:-1])
    with pytest.raises(ValueError, match="non-finite"):
        dataclasses.replace(good, u=np.where(good.u > 500, np.inf, good.u))
