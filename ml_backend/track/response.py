"""The detector's response, undone: solved weights -> the weights that made the face.

The landmark solve reads the expression through the front end's landmarks, which answer some
expressions weakly (a lid gap that never closes fully, a funnel read as a pucker and a jaw).
:class:`ExpressionResponse` is a linear map, per target channel, from all K solved weights
(and 1) to that channel's weight, fitted on faces rendered with known weights and tracked
through the real front end and solve (``tools/fit_expression_response.py``; another renderer and
other identities than the benchmark's).  A ridge toward the identity keeps channels the renders
do not exercise as solved.  Applied per frame before smoothing (``TrackOptions.response``).

File (``ml_backend/assets/expression_response.npz``, format :data:`FORMAT` v:data:`VERSION`):
``names (K,)`` str, ``targets (C,)`` str, ``matrix (K + 1, C)`` float32, ``meta ()`` JSON str.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FormatError, InputError

FORMAT = "facepersona.expression_response"
VERSION = 1
ASSET = Path(__file__).resolve().parents[1] / "assets" / "expression_response.npz"
RIDGE = 1.0
"""Pull of each target's row toward the identity (reading the channel as solved), in units of
squared weight summed over training frames (leave-identities-out r on the training renders:
funnel 0.40 -> 0.56 at 1, 0.49 at 5, 0.41 at 30; docs/tracking.md)."""


@dataclass(frozen=True)
class ExpressionResponse:
    """``matrix (K + 1, C)``: target channel c's weight is ``[w, 1] @ matrix[:, c]``."""

    names: tuple[str, ...]
    targets: tuple[str, ...]
    matrix: np.ndarray
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.matrix.shape != (len(self.names) + 1, len(self.targets)):
            raise FormatError(
                f"expression response matrix is {self.matrix.shape}, expected "
                f"({len(self.names) + 1}, {len(self.targets)}); fit it again"
            )
        missing = [t for t in self.targets if t not in self.names]
        if missing:
            raise FormatError(f"expression response targets {missing} are not among its channels")

    def apply(self, weights: np.ndarray, names: tuple[str, ...]) -> np.ndarray:
        """``weights (T, K)`` over ``names`` with the target channels re-read, in [0, 1]."""
        if tuple(names) != self.names:
            raise InputError(
                "the expression response was fitted for other channels than this persona's; "
                "track with TrackOptions(response=False) or fit it for these channels"
            )
        w = np.asarray(weights, np.float64)
        design = np.concatenate([w, np.ones((len(w), 1))], axis=1)
        out = w.copy()
        columns = [self.names.index(t) for t in self.targets]
        out[:, columns] = np.clip(design @ self.matrix, 0.0, 1.0)
        return out


def fit_response(
    solved: np.ndarray,
    true: np.ndarray,
    names: tuple[str, ...],
    targets: tuple[str, ...],
    ridge: float = RIDGE,
) -> ExpressionResponse:
    """Ridge fit of ``true (N, K)`` target columns from ``solved (N, K)``, toward the identity."""
    design = np.concatenate([np.asarray(solved, np.float64), np.ones((len(solved), 1))], axis=1)
    columns = [names.index(t) for t in targets]
    prior = np.zeros((design.shape[1], len(targets)))
    prior[columns, np.arange(len(targets))] = 1.0
    normal = design.T @ design + ridge * np.eye(design.shape[1])
    rhs = design.T @ np.asarray(true, np.float64)[:, columns] + ridge * prior
    return ExpressionResponse(tuple(names), tuple(targets), np.linalg.solve(normal, rhs).astype(np.float32))


def save(response: ExpressionResponse, path: Path) -> Path:
    """Write ``response`` to ``path`` (npz, no pickles)."""
    meta = {"format": FORMAT, "version": VERSION, **response.meta}
    np.savez_compressed(
        path,
        names=np.asarray(response.names),
        targets=np.asarray(response.targets),
        matrix=response.matrix.astype(np.float32),
        meta=np.asarray(json.dumps(meta)),
    )
    return path


def load(path: Path = ASSET) -> ExpressionResponse:
    """The response at ``path`` (default: the shipped one), validated."""
    try:
        with np.load(path, allow_pickle=False) as data:
            meta = json.loads(str(data["meta"]))
            names, targets, matrix = data["names"], data["targets"], data["matrix"]
    except (OSError, KeyError, ValueError) as error:
        raise FormatError(f"{path}: not an expression response ({error}); fit it again") from error
    if meta.get("format") != FORMAT or meta.get("version") != VERSION:
        raise FormatError(
            f"{path}: expected {FORMAT} v{VERSION}, got {meta.get('format')} v{meta.get('version')}"
        )
    if not np.all(np.isfinite(matrix)):
        raise FormatError(f"{path}: the response holds NaN or infinite values; fit it again")
    meta = {k: v for k, v in meta.items() if k not in ("format", "version")}
    return ExpressionResponse(tuple(str(n) for n in names), tuple(str(t) for t in targets), matrix, meta)
