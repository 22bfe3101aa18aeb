"""Fit the detector's expression response (``ml_backend/track/response.py``) on rendered faces.

The set is ``tools/make_expression_set.py``'s format rendered with another renderer and other
identities than the benchmark's (default: Workbench, seeds from 30000:
``python tools/make_expression_set.py out/expr_train --engine workbench --first-seed 30000
--identities 100``).  Each identity goes through ``analyze``, ``personalize`` and ``track`` with
the response off; the solved weights (cached in ``SET/solved.npz``) are regressed onto the true
ones.  Prints leave-identities-out r per target channel (solved vs re-read) and writes the
asset.

Usage: ``python tools/fit_expression_response.py SET [--out ml_backend/assets/expression_response.npz]``
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO_ROOT))

from ml_backend.bench.expressions import CHANNELS, load_set, pearson  # noqa: E402
from ml_backend.track import response  # noqa: E402

FOLDS = 5


def solved_weights(root: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple[str, ...]]:
    """``solved (N, K)``, ``true (N, K)``, ``identity (N,)`` over the set (cached)."""
    from ml_backend.personalize.feedforward import personalize
    from ml_backend.texture.persona_texture import TextureSource
    from ml_backend.track import TrackOptions, track
    from ml_backend.video import analyze

    cache = root / "solved.npz"
    if cache.exists():
        with np.load(cache, allow_pickle=False) as data:
            return data["solved"], data["true"], data["identity"], tuple(str(n) for n in data["names"])
    _, folders = load_set(root)
    solved, true, identity, names = [], [], [], ()
    for i, folder in enumerate(folders):
        truth = np.load(folder / "truth.npz", allow_pickle=False)
        with tempfile.TemporaryDirectory() as tmp:
            work = Path(tmp) / "work"
            analysis = analyze(folder / "frames", work, select=len(truth["weights"]))
            if not analysis.found.all():
                print(f"{folder.name}: the front end missed a frame, skipped", flush=True)
                continue
            persona = personalize(work, texture=TextureSource.MODEL)
            motion = track(work, persona, TrackOptions(smooth=False, response=False, couple_blinks=False))
        names = persona.blendshape_names
        solved.append(motion.weights)
        true.append(truth["weights"])
        identity.append(np.full(len(motion.weights), i))
        print(f"{folder.name}: {i + 1}/{len(folders)}", flush=True)
    out = np.concatenate(solved), np.concatenate(true), np.concatenate(identity), names
    np.savez_compressed(cache, solved=out[0], true=out[1], identity=out[2], names=np.asarray(names))
    return out


def cross_validated(solved, true, identity, names, targets, ridge) -> np.ndarray:
    """Re-read weights ``(N, K)``, each identity fold predicted by a fit on the others."""
    out = solved.astype(np.float64).copy()
    folds = np.unique(identity) % FOLDS
    for fold in range(FOLDS):
        held = np.isin(identity, np.unique(identity)[folds == fold])
        fitted = response.fit_response(solved[~held], true[~held], names, targets, ridge)
        out[held] = fitted.apply(solved[held], names)
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("set", type=Path)
    parser.add_argument("--out", type=Path, default=response.ASSET)
    parser.add_argument("--ridge", type=float, default=response.RIDGE)
    args = parser.parse_args(argv)
    solved, true, identity, names = solved_weights(args.set)
    targets = tuple(c for c in CHANNELS if c in names)
    again = cross_validated(solved, true, identity, names, targets, args.ridge)
    print(f"{len(np.unique(identity))} identities, {len(solved)} frames; ridge {args.ridge}")
    print("| channel | solved r | re-read r (held-out identities) |")
    print("|---|---|---|")
    for t in targets:
        j = names.index(t)
        print(f"| {t} | {pearson(solved[:, j], true[:, j]):.2f} | {pearson(again[:, j], true[:, j]):.2f} |")
    fitted = response.fit_response(solved, true, names, targets, args.ridge)
    meta = json.loads(json.dumps({"set": str(args.set), "frames": len(solved), "ridge": args.ridge}))
    response.save(response.ExpressionResponse(fitted.names, fitted.targets, fitted.matrix, meta), args.out)
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
