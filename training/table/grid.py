"""The cells of Table 1 and the paper's figures for each.

The paper (Table 1) trains each of three variants under each of four model errors in two
tasks, and reports per cell the training crashes and the mean ± std duration of 20 test
flights of the final policy. A cell here also names its training seed: one training run is
not a measurement of a method, so ``--seeds N`` trains every cell N times. The grid is the
registries' (flightstack/core/registry.py): every registered task, model error and variant,
in the order registered (the paper's first); a cell the paper has no figures for shows N/A
for them.
"""

from __future__ import annotations

from dataclasses import dataclass

from flightstack.core.registry import MODEL_ERRORS, VARIANTS, default_variant_names, task_names


@dataclass(frozen=True)
class PaperCell:
    """The paper's figures for a cell; None where it reports N/A (too many crashes)."""

    crashes: int | None
    duration_mean_s: float | None
    duration_std_s: float | None


def _row(*cells: tuple) -> list[PaperCell]:
    return [PaperCell(*c) for c in cells]


_NA = (None, None, None)
NOT_IN_PAPER = PaperCell(*_NA)
"""The paper's figures of a cell it did not run (a registered task, model error or variant of
our own): N/A."""
PAPER_VARIANTS = ("offline", "mpc-true-cost", "mpc-surrogate")
"""The paper's variants, in the order of its Table 1's columns (docs/decisions.md §13)."""
PAPER: dict[tuple[str, str, str], PaperCell] = {
    (task, error, variant): cell
    for task, rows in {
        "cylinder": {
            "none": _row((1, 56.9, 27.3), (0, 35.8, 22.5), (0, 53.4, 22.5)),
            "mass": _row((1, 11.3, 5.2), (0, 6.9, 2.6), (0, 34.4, 8.4)),
            "rotor-bias": _row((46, 60.0, 15.8), (0, 56.1, 30.8), (0, 95.7, 9.8)),
            "perturbed": _row(_NA, (4, 20.8, 9.8), (0, 60.5, 27.0)),
        },
        "hallway": {
            "none": _row((0, 46.2, 28.4), (0, 35.2, 13.3), (0, 35.2, 20.0)),
            "mass": _row((0, 21.7, 5.8), (0, 15.7, 1.3), (0, 31.8, 15.7)),
            "rotor-bias": _row((76, 26.0, 21.1), (0, 51.1, 28.6), (0, 28.5, 16.2)),
            "perturbed": _row(_NA, (0, 9.9, 4.2), (0, 55.2, 17.5)),
        },
    }.items()
    for error, cells in rows.items()
    for variant, cell in zip(PAPER_VARIANTS, cells, strict=True)
}
"""(task, model error, variant) -> the paper's Table 1 entry."""


def paper_figures(key: tuple[str, str, str]) -> PaperCell:
    """The paper's figures of (task, model error, variant); NOT_IN_PAPER if it has none."""
    return PAPER.get(key, NOT_IN_PAPER)


@dataclass(frozen=True)
class Cell:
    """One training run of the table and its test flights."""

    task: str
    model_error: str
    variant: str
    seed: int

    @property
    def name(self) -> str:
        """Its folder name: <task>__<model-error>__<variant>__s<seed>."""
        return f"{self.task}__{self.model_error}__{self.variant}__s{self.seed}"

    @property
    def paper(self) -> PaperCell:
        """The paper's figures (NOT_IN_PAPER for a cell it did not run)."""
        return paper_figures((self.task, self.model_error, self.variant))

    @property
    def order(self) -> tuple[int, int, int, int]:
        """Its place in the table: task, model error, variant (each in the order registered,
        the paper's first), then seed."""
        return (task_names().index(self.task), MODEL_ERRORS.names().index(self.model_error),
                VARIANTS.names().index(self.variant), self.seed)


def cells(tasks: tuple[str, ...] | None = None, model_errors: tuple[str, ...] | None = None,
          variants: tuple[str, ...] | None = None, seeds: int = 1,
          first_seed: int = 0) -> list[Cell]:
    """The selected cells (None: every registered task and model error, the default
    variants) in the table's order (task, model error, variant), training seeds first_seed ..
    first_seed + seeds - 1 innermost."""
    variants = default_variant_names() if variants is None else variants
    return [Cell(t, e, v, s) for t in task_names() if tasks is None or t in tasks
            for e in MODEL_ERRORS.names() if model_errors is None or e in model_errors
            for v in VARIANTS.names() if v in variants
            for s in range(first_seed, first_seed + seeds)]
