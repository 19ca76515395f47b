"""No MAVLink unit conversion outside the message table and the codec (docs/design.md §4).

Every source file of the project's packages but flightstack/core/messages.py and
flightstack/core/codec.py is read as Python and searched for what a unit conversion between
SI values and MAVLink fields looks like: a product or quotient with a power of ten of the
wire's units (1e7 for 1e-7 degrees; 100 for cm, cm/s, cdeg, cA, %; 1000 for mm, ms, mV and
MANUAL_CONTROL; 1e4 for MISSION_ITEM; 1e6 for µs; 1e9 for ns; and their inverses) and
degrees <-> radians. ALLOWED lists what is not one, each with the reason.
"""

from __future__ import annotations

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("flightstack", "groundstation", "training", "deploy", "benchmarks")
"""The project's source packages."""
CONVERTERS = ("flightstack/core/messages.py", "flightstack/core/codec.py")
"""Where MAVLink units convert: the message table and the codec."""
SCALES = {100, 1000, 1e4, 1e6, 1e7, 1e9, 0.01, 1e-3, 1e-4, 1e-6, 1e-7, 1e-9}
"""The powers of ten of MAVLink's field units."""
ANGLES = {"degrees", "radians", "deg2rad", "rad2deg"}
"""math's and numpy's degree <-> radian conversions."""

ALLOWED = {
    "benchmarks/": "the benchmarks time the host: perf_counter seconds and ns shown in µs and "
                   "ms, no message field",
    "deploy/timing.py": "the deploy process's own latencies (perf_counter ns) in µs, no field",
    "flightstack/sitlcli.py": "--spin-us is given in µs on the command line, not a field",
    "deploy/onboardlink.py:wait_s * 1e3": "select.poll takes its timeout in ms (an OS call)",
    "training/gps.py:seed": "seed * 1000 + k numbers the rollouts' noise seeds, not a unit",
}
"""Files (or a file's call or name, after ':') whose scales are not MAVLink units, and why.

Besides these, by rule: a constant written in another unit at its definition (an upper-case
name assigned at module or class level: ``MAX_TILT_RAD = math.radians(30.0)``, its name saying
the unit); a number shown to a person (an f-string's value); and math.radians of a value in
degrees by its own definition (its name ends in ``_deg``: world files and task headings,
docs/design.md §5) or of a PX4 parameter (``params[...]``: the parameter table keeps PX4's
units, and PARAM_VALUE carries the value as it is)."""


def _is_scale(node: ast.AST) -> bool:
    """A literal power of ten of a MAVLink unit."""
    return (isinstance(node, ast.Constant) and isinstance(node.value, int | float)
            and not isinstance(node.value, bool) and node.value in SCALES)


def _angle_call(node: ast.AST) -> str | None:
    """'math.radians' (or another of ANGLES) if node calls one, else None."""
    if isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute) and (
            node.func.attr in ANGLES and isinstance(node.func.value, ast.Name)
            and node.func.value.id in ("math", "np", "numpy")):
        return f"{node.func.value.id}.{node.func.attr}"
    return None


def _degrees_by_definition(call: ast.Call, source: str) -> bool:
    """math.radians of a ``..._deg`` value or of a PX4 parameter ``params[...]``."""
    if _angle_call(call) not in ("math.radians", "np.deg2rad", "np.radians") or not call.args:
        return False
    text = ast.get_source_segment(source, call.args[0]) or ""
    return "_deg" in text or "params[" in text


class _Finder(ast.NodeVisitor):
    """The conversions of one module, as (line, text), outside the rules' exceptions."""

    def __init__(self, source: str):
        self.source = source
        self.found: list[tuple[int, str]] = []
        self._exempt = 0
        self._depth = 0

    def _visit_exempt(self, node: ast.AST) -> None:
        self._exempt += 1
        self.generic_visit(node)
        self._exempt -= 1

    def visit_FormattedValue(self, node: ast.FormattedValue) -> None:
        self._visit_exempt(node)

    def visit_Assign(self, node: ast.Assign) -> None:
        constant = all(isinstance(t, ast.Name) and t.id.isupper() for t in node.targets)
        if constant and self._depth == 0:  # at module or class level
            self._visit_exempt(node)
        else:
            self.generic_visit(node)

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._depth += 1
        self.generic_visit(node)
        self._depth -= 1

    visit_AsyncFunctionDef = visit_FunctionDef

    def visit_BinOp(self, node: ast.BinOp) -> None:
        if not self._exempt and isinstance(node.op, ast.Mult | ast.Div) and (
                _is_scale(node.left) or _is_scale(node.right)):
            self.found.append((node.lineno, ast.get_source_segment(self.source, node)))
        self.generic_visit(node)

    def visit_Call(self, node: ast.Call) -> None:
        if not self._exempt and _angle_call(node) and not _degrees_by_definition(
                node, self.source):
            self.found.append((node.lineno, ast.get_source_segment(self.source, node)))
        self.generic_visit(node)


def _allowed(path: str, text: str) -> bool:
    """Whether ALLOWED names this file, or this file's call or name in the conversion."""
    for entry in ALLOWED:
        where, _, what = entry.partition(":")
        if path.startswith(where) and (not what or what in text):
            return True
    return False


def conversions() -> list[str]:
    """Every conversion outside the table and the codec, as 'path:line: text'."""
    out = []
    for package in PACKAGES:
        for file in sorted((ROOT / package).rglob("*.py")):
            path = file.relative_to(ROOT).as_posix()
            if path in CONVERTERS:
                continue
            source = file.read_text()
            finder = _Finder(source)
            finder.visit(ast.parse(source))
            out += [f"{path}:{line}: {text}" for line, text in finder.found
                    if not _allowed(path, text)]
    return out


def test_units_convert_only_in_the_table_and_the_codec():
    found = conversions()
    assert not found, "unit conversions outside messages.py and codec.py:\n" + "\n".join(found)


def test_the_search_finds_a_conversion():
    """The search itself: each kind of conversion is found, each exception is not."""
    source = ("import math\nMAX_RAD = math.radians(30.0)\n"
              "def f(msg, t_s, start, params):\n"
              "    a = msg.alt * 1e-3\n    b = t_s * 1e6\n    c = math.degrees(msg.yaw)\n"
              "    d = math.radians(start.yaw_deg)\n    e = math.radians(params['X'])\n"
              "    g = f'{t_s * 1000:.0f} ms'\n    h = x / 100.0\n    return 2 * t_s\n")
    finder = _Finder(source)
    finder.visit(ast.parse(source))
    assert [line for line, _ in finder.found] == [4, 5, 6, 10]
