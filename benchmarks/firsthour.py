"""A new user's first hour on this machine: the README's two commands in a fresh clone.

The README's first screen promises two commands that work on a fresh machine: the install and
the demo, the install of the test tools and the tests. This part times them as a user meets
them: ``git clone`` of this repository's committed HEAD into a temporary folder, a new virtual
environment, an empty numba cache, then each command of the README as written, in the
clone, one after the other:

1. ``pip install -e '.[train]'`` (from the package registries),
2. ``mpcgps demo`` (the first run: the kernels compile first),
3. ``pip install -e '.[test]'``,
4. ``pytest`` (the README's test command: the default suite).

One sample each (a rerun would find the cache warm). On request only (``--only firsthour``):
it takes as long as those four take, a quarter of an hour or more, and needs the registries.
A command that fails ends the part with a RuntimeError naming it.
"""

from __future__ import annotations

import os
import subprocess
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

from benchmarks.stats import Row

SECTION = "first hour (the README's commands in a fresh clone)"
REPO_ROOT = Path(__file__).resolve().parent.parent
"""The repository whose HEAD is cloned."""
STEPS = (("install: pip install -e '.[train]'", "pip install -e '.[train]'"),
         ("demo: mpcgps demo", "mpcgps demo"),
         ("test install: pip install -e '.[test]'", "pip install -e '.[test]'"),
         ("tests: pytest", "pytest"))
"""(row name, the README's command) in the README's order."""
TESTS_TARGET_S = 600.0
"""The default suite on 2 cores: under 10 minutes."""


@dataclass(frozen=True)
class FirstHourConfig:
    """Where the clone is made (None: a temporary folder) and each command's time limit."""

    workdir: Path | None = None
    timeout_s: float = 3600.0


def _run(command: str, cwd: Path, env: dict, timeout_s: float, log: Path) -> float:
    """Wall seconds of one shell command in cwd with env; RuntimeError if it fails."""
    t0 = time.monotonic()
    with open(log, "ab") as out:
        code = subprocess.run(["bash", "-c", command], cwd=cwd, env=env, stdout=out,
                              stderr=subprocess.STDOUT, timeout=timeout_s).returncode
    seconds = time.monotonic() - t0
    if code != 0:
        tail = log.read_text(errors="replace")[-1500:]
        raise RuntimeError(f"first hour: `{command}` exited {code} after {seconds:.0f} s:\n{tail}")
    return seconds


def run(config: FirstHourConfig) -> list[Row]:
    """Rows: each README command's wall time in a fresh clone, and the whole."""
    with tempfile.TemporaryDirectory(prefix="mpcgps-firsthour-",
                                     dir=config.workdir) as tmp:
        root = Path(tmp)
        clone, venv, log = root / "clone", root / "venv", root / "firsthour.log"
        subprocess.run(["git", "clone", "--quiet", str(REPO_ROOT), str(clone)], check=True)
        subprocess.run(["python3", "-m", "venv", str(venv)], check=True)
        env = {k: v for k, v in os.environ.items() if not k.startswith(("VIRTUAL_ENV", "PYTHON"))}
        env.update(PATH=f"{venv / 'bin'}:{env.get('PATH', '')}", VIRTUAL_ENV=str(venv),
                   NUMBA_CACHE_DIR=str(root / "numba-cache"))
        _run("python -m pip install --quiet --upgrade pip", clone, env, config.timeout_s, log)
        seconds = [(name, _run(command, clone, env, config.timeout_s, log))
                   for name, command in STEPS]
    note = (f"a fresh clone of {REPO_ROOT.name}'s HEAD, a new venv, an empty numba cache; "
            "the README's commands in its order, one sample each")
    rows = [Row(name, "s", [s], target=TESTS_TARGET_S if name.startswith("tests") else None,
                higher_is_better=False, section=SECTION, note=note) for name, s in seconds]
    rows.append(Row("install and demo (the README's first command)", "s",
                    [seconds[0][1] + seconds[1][1]], section=SECTION, note=note))
    return rows
