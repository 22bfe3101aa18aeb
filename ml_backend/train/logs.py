"""Training log: one CSV row per logged step and a loss-curve PNG (matplotlib, Agg canvas)."""

from __future__ import annotations

import csv
import math
from pathlib import Path

from ..errors import FormatError

FIXED_COLUMNS = ("step", "stage", "elapsed_s", "total")
FIGURE_SIZE_IN = (9.0, 5.0)
FIGURE_DPI = 100


class CsvLog:
    """Append-only CSV with a fixed header; reopening an existing log (resume) checks the header."""

    def __init__(self, path: Path, terms: tuple[str, ...]) -> None:
        self.path = path
        self.columns = (*FIXED_COLUMNS, *terms)
        if path.exists() and path.stat().st_size:
            with path.open(newline="") as handle:
                header = next(csv.reader(handle), None)
            if tuple(header or ()) != self.columns:
                raise FormatError(
                    f"training log {path} has columns {header}, expected {list(self.columns)}; "
                    "use a new output folder for a different configuration"
                )
        else:
            path.parent.mkdir(parents=True, exist_ok=True)
            with path.open("w", newline="") as handle:
                csv.writer(handle).writerow(self.columns)

    def append(self, step: int, stage: int, elapsed_s: float, total: float, terms: dict[str, float]) -> None:
        """One row; terms not computed in this configuration are left empty."""
        row = [step, stage, f"{elapsed_s:.1f}", f"{total:.6g}"]
        row += [f"{terms[name]:.6g}" if name in terms else "" for name in self.columns[len(FIXED_COLUMNS) :]]
        with self.path.open("a", newline="") as handle:
            csv.writer(handle).writerow(row)

    def truncate_after(self, step: int) -> None:
        """Drop rows logged after ``step`` (a resumed run repeats them)."""
        rows = read_log(self.path)
        with self.path.open("w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(self.columns)
            for row in rows:
                if int(float(row["step"])) <= step:
                    writer.writerow([row[c] for c in self.columns])


def read_log(path: Path) -> list[dict[str, str]]:
    """All rows of a training CSV as dicts."""
    with path.open(newline="") as handle:
        return list(csv.DictReader(handle))


def plot_losses(csv_path: Path, png_path: Path) -> None:
    """Loss curves (log scale, one line per term plus the total) from the CSV into a PNG."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    rows = read_log(csv_path)
    figure = Figure(figsize=FIGURE_SIZE_IN, dpi=FIGURE_DPI)
    FigureCanvasAgg(figure)
    axes = figure.add_subplot(1, 1, 1)
    if rows:
        columns = [c for c in rows[0] if c not in FIXED_COLUMNS[:3]]
        steps = [int(float(r["step"])) for r in rows]
        for column in columns:
            points = [(s, float(r[column])) for s, r in zip(steps, rows, strict=True) if r[column]]
            points = [(s, v) for s, v in points if v > 0 and math.isfinite(v)]
            if points:
                axes.plot(
                    *zip(*points, strict=True), label=column, linewidth=2.0 if column == "total" else 1.0
                )
        stage2 = [s for s, r in zip(steps, rows, strict=True) if r["stage"] == "2"]
        if stage2:
            axes.axvline(stage2[0], color="gray", linestyle="--", label="stage 2")
        axes.set_yscale("log")
        axes.legend(fontsize="small", ncol=2)
    axes.set_xlabel("step")
    axes.set_ylabel("loss (unweighted terms, weighted total)")
    axes.set_title("FacePersona training")
    png_path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(png_path)
