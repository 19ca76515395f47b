"""The import graph: the pure layer (flightstack.core) imports nothing of the parts above it, the
vehicle's rooms import only what lies below them, and deploy imports nothing but the pure layer and
itself (issues G and K; docs/design.md §7)."""

from __future__ import annotations

import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import flightstack.core

PARTS = ("flightstack", "groundstation", "training", "deploy", "benchmarks")
"""The project's top-level packages."""


def loaded_by(modules: list[str]) -> list[str]:
    """The project's modules a fresh interpreter has loaded after importing ``modules``."""
    code = (f"import importlib, json, sys\nfor m in {modules!r}: importlib.import_module(m)\n"
            f"print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in {PARTS!r})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=120, check=True)
    return json.loads(out.stdout)


def test_the_pure_layer_imports_nothing_above_it():
    core = [f"flightstack.core.{m.name}" for m in
            pkgutil.iter_modules([str(Path(flightstack.core.__file__).parent)])]
    assert "flightstack.core.wire" in core and "flightstack.core.codec" in core
    outside = [m for m in loaded_by(core) if m not in ("flightstack", "flightstack.core")
               and not m.startswith("flightstack.core.")]
    assert not outside, outside


def test_deploy_imports_only_the_pure_layer():
    deploy = ["deploy.cli", "deploy.runner", "deploy.onboardlink", "deploy.policy",
              "deploy.compiled", "deploy.watchdog", "deploy.timing"]
    outside = [m for m in loaded_by(deploy)
               if not (m in ("flightstack", "flightstack.core", "deploy")
                       or m.startswith(("flightstack.core.", "deploy.")))]
    assert not outside, outside


def modules_of(package: str) -> list[str]:
    """Every module of a package and of its subpackages, but ``__main__``."""
    root = Path(__file__).resolve().parents[2] / package.replace(".", "/")
    return [f"{package}.{m.name}" for m in pkgutil.walk_packages([str(root)])
            if not m.name.endswith("__main__")]


ROOMS = {"flightstack.sim": ("flightstack.core",),
         "flightstack.autopilot": ("flightstack.core",),
         "flightstack.mavlink": ("flightstack.core", "flightstack.autopilot")}
"""Each room of the vehicle process and the rooms below it that it may import."""


def test_each_room_of_the_vehicle_imports_only_the_rooms_below_it():
    for room, below in ROOMS.items():
        modules = modules_of(room)
        assert len(modules) >= 4, (room, modules)
        outside = [m for m in loaded_by(modules) if m not in ("flightstack", room)
                   and not m.startswith(tuple(f"{r}." for r in (room, *below)))
                   and m not in below]
        assert not outside, (room, outside)


def test_the_vehicle_process_keeps_no_module_beside_its_rooms_but_the_top():
    top = {m.name for m in pkgutil.iter_modules([str(Path(flightstack.core.__file__).parents[1])])
           if not m.ispkg}
    assert top == {"__main__", "cli", "kernels", "launch", "plots", "processes", "px4ports",
                   "px4standin", "px4suite", "server", "sitlcli", "worldcli"}, top


def test_data_flows_one_way_vehicle_then_ground_station_then_training():
    # flightstack.cli dispatches upwards by name, as the console script on top of every part.
    vehicle = [m for m in modules_of("flightstack") if m != "flightstack.cli"]
    above_vehicle = [m for m in loaded_by(vehicle) if m.split(".")[0] != "flightstack"]
    assert not above_vehicle, above_vehicle
    above_ground = [m for m in loaded_by(modules_of("groundstation"))
                    if m.split(".")[0] not in ("flightstack", "groundstation")]
    assert not above_ground, above_ground
