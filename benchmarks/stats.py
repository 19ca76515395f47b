"""Summaries of repeated measurements and the result table.

A benchmark row is the median, p10 and p90 of one figure measured several times in one run
(each repetition timing many calls), because the machine is shared and noisy: the median
resists the outliers a busy neighbour causes, p10/p90 show the spread.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) of values, linear interpolation between order statistics."""
    data = sorted(values)
    if not data:
        return math.nan
    if len(data) == 1:
        return float(data[0])
    pos = (len(data) - 1) * q / 100.0
    lo = math.floor(pos)
    hi = min(lo + 1, len(data) - 1)
    return float(data[lo] + (data[hi] - data[lo]) * (pos - lo))


@dataclass
class Row:
    """One line of the table: a figure summarised over its repetitions."""

    name: str
    """What was measured."""
    unit: str
    """Unit of median, p10 and p90."""
    samples: list[float]
    """One value per repetition."""
    target: float | None = None
    """The figure the project aims at; None for an informational row."""
    higher_is_better: bool = True
    """Direction of the target: value >= target (True) or value <= target (False)."""
    note: str = ""
    """How it was measured, shown under the table."""
    section: str = ""
    """Group of the row (in-process, closed loop, ratio)."""
    median: float = field(init=False)
    """Median over the repetitions."""
    p10: float = field(init=False)
    """10th percentile over the repetitions."""
    p90: float = field(init=False)
    """90th percentile over the repetitions."""

    def __post_init__(self) -> None:
        self.median = float(statistics.median(self.samples)) if self.samples else math.nan
        self.p10 = percentile(self.samples, 10)
        self.p90 = percentile(self.samples, 90)

    @property
    def ok(self) -> bool | None:
        """Whether the median meets the target (None without a target)."""
        if self.target is None:
            return None
        if self.higher_is_better:
            return self.median >= self.target
        return self.median <= self.target

    def target_text(self) -> str:
        """'>= 1000' style text of the target, '' without one."""
        if self.target is None:
            return ""
        return f"{'>=' if self.higher_is_better else '<='} {_number(self.target)}"

    def to_dict(self) -> dict:
        """JSON-ready form."""
        d = asdict(self)
        d["ok"] = self.ok
        d["target_text"] = self.target_text()
        return d


def ratio_row(name: str, num: Row, den: Row, note: str = "",
              target: float | None = None) -> Row:
    """Ratio of two rows' samples repetition by repetition (their medians if lengths differ),
    at most ``target`` where one is given."""
    if len(num.samples) == len(den.samples):
        samples = [a / b for a, b in zip(num.samples, den.samples, strict=True) if b]
    else:
        samples = [num.median / den.median]
    note = note or f"{num.name.strip()} / {den.name.strip()}"
    return Row(name, "x", samples, target=target, higher_is_better=False, note=note,
               section="ratio")


def _number(value: float) -> str:
    """Compact rendering: 3 significant digits, thousands without a decimal point."""
    if not math.isfinite(value):
        return str(value)
    if abs(value) >= 1000:
        return f"{value:,.0f}"
    if abs(value) >= 100:
        return f"{value:.0f}"
    if abs(value) >= 10:
        return f"{value:.1f}"
    return f"{value:.3g}" if abs(value) >= 0.01 else f"{value:.2e}"


def format_table(rows: Sequence[Row]) -> str:
    """The rows as an aligned text table grouped by section, each distinct note once below it.

    A row with a note carries its footnote number ``[k]`` after its name.
    """
    header = ("name", "median", "p10", "p90", "unit", "target", "ok?")
    notes: list[str] = []
    grouped: list[tuple[str, list[tuple[str, ...]]]] = []
    for row in rows:
        name = row.name
        if row.note:
            if row.note not in notes:
                notes.append(row.note)
            name = f"{name} [{notes.index(row.note) + 1}]"
        cells = (name, _number(row.median), _number(row.p10), _number(row.p90), row.unit,
                 row.target_text(), {None: "", True: "ok", False: "MISS"}[row.ok])
        if not grouped or grouped[-1][0] != row.section:
            grouped.append((row.section, []))
        grouped[-1][1].append(cells)
    all_cells = [header] + [c for _, group in grouped for c in group]
    widths = [max(len(c[i]) for c in all_cells) for i in range(len(header))]

    def fmt(cells: tuple[str, ...]) -> str:
        parts = [cells[0].ljust(widths[0])]
        parts += [c.rjust(w) for c, w in zip(cells[1:4], widths[1:4], strict=True)]
        parts += [c.ljust(w) for c, w in zip(cells[4:], widths[4:], strict=True)]
        return "  ".join(parts).rstrip()

    rule = "-" * len(fmt(header))
    out = [fmt(header), rule]
    for section, group in grouped:
        if section:
            out.append(f"[{section}]")
        out.extend(fmt(c) for c in group)
    out.append(rule)
    out.extend(f"[{k}] {text}" for k, text in enumerate(notes, start=1))
    return "\n".join(out)
