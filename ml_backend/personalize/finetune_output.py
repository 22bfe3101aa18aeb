"""What ``train-personalization`` writes: the fine-tuned ONNX nets, the persona and the report.

Everything is written to temporary names inside ``out_dir`` and renamed at the end, so a
cancelled run leaves earlier results in place.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import threading
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..outputs import FILE_OVERHEAD_BYTES, check_output_dir, file_bytes, persona_estimate
from ..progress import check_cancel

PERSONA_FILE = "persona.persona"
MODELS_SUBDIR = "models"
REPORT_FILE = "finetune_report.json"
NETS_FALLBACK_BYTES = 22_000_000
"""Size of the exported ModelNet + TrackNet ONNX when the nets started from cannot be measured
(the shipped nets are about 21.5 MB)."""


def nets_bytes(models_dir: str | Path) -> int:
    """Size of the ModelNet and TrackNet ONNX files in ``models_dir`` (the fine-tuned ones have
    the same layers), or :data:`NETS_FALLBACK_BYTES` where they cannot be read."""
    from ..errors import FormatError
    from ..formats.nets_info import read_info

    folder = Path(models_dir)
    try:
        names = list(read_info(folder).files.values())
    except (FormatError, OSError):
        return NETS_FALLBACK_BYTES
    measured = file_bytes(*(folder / str(name) for name in names))
    return measured or NETS_FALLBACK_BYTES


def check_outputs(out_dir: str | Path, models_dir: str | Path) -> Path:
    """``out_dir`` checked writable (it may not exist yet) with room for the fine-tuned nets (as
    large as those in ``models_dir``), the persona and the report; raises InputError."""
    from ..texture.persona_texture import DEFAULT_TEXTURE_SIZE

    estimate = nets_bytes(models_dir) + persona_estimate(DEFAULT_TEXTURE_SIZE) + FILE_OVERHEAD_BYTES
    return check_output_dir(out_dir, estimate)


@dataclass
class FinetuneResult:
    """What a run produced and measured (all errors on held-out frames)."""

    persona_path: Path
    models_dir: Path
    report_path: Path
    steps: int
    seconds: float
    stopped: str
    start: str
    before: dict[str, float] = field(default_factory=dict)
    after: dict[str, float] = field(default_factory=dict)
    train_frames: list[int] = field(default_factory=list)
    holdout_frames: list[int] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        data = asdict(self)
        for key in ("persona_path", "models_dir", "report_path"):
            data[key] = str(data[key])
        return data


def write_outputs(
    out_dir: Path,
    workdir: str | Path,
    analysis: Any,
    train_pos: np.ndarray,
    held_pos: np.ndarray,
    modelnet: Any,
    tracknet: Any,
    config: Any,
    template: Any,
    run_personalize: Any,
    cancel: threading.Event | None,
    record: dict[str, Any],
) -> FinetuneResult:
    from ..formats import persona as persona_format
    from ..nets.export import export_models

    out_dir.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=".finetune-", dir=out_dir))
    try:
        models = staging / MODELS_SUBDIR
        base_steps = int(record.get("base_steps", 0))
        base = {"steps": base_steps + int(record["finetuned_steps"])}
        export_models(
            modelnet,
            tracknet,
            template.masks,
            config,
            models,
            template_id=template.template_id,
            blendshape_names=template.names,
            record={**base, **record},
        )
        train_frames = [int(f) for f in analysis.frame_indices[train_pos]]
        persona = run_personalize(workdir, frames=train_frames, models_dir=models)
        meta = dict(persona.metadata)
        meta["finetuned"] = record
        persona = persona_format.Persona(**{**_persona_fields(persona), "metadata": meta})
        persona_format.save(persona, staging / PERSONA_FILE)
        check_cancel(cancel)
        final_models = out_dir / MODELS_SUBDIR
        if final_models.exists():
            old = staging / "old-models"
            os.replace(final_models, old)
        os.replace(models, final_models)
        os.replace(staging / PERSONA_FILE, out_dir / PERSONA_FILE)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return FinetuneResult(
        persona_path=out_dir / PERSONA_FILE,
        models_dir=out_dir / MODELS_SUBDIR,
        report_path=out_dir / REPORT_FILE,
        steps=0,
        seconds=0.0,
        stopped="",
        start="",
        train_frames=[int(f) for f in analysis.frame_indices[train_pos]],
        holdout_frames=[int(f) for f in analysis.frame_indices[held_pos]],
    )


def _persona_fields(persona: Any) -> dict[str, Any]:
    names = (
        "template_id",
        "blendshape_names",
        "neutral",
        "blendshapes",
        "faces",
        "uv",
        "albedo",
        "albedo_dynamic",
        "masks",
        "vertex_part",
        "face_part",
    )
    return {name: getattr(persona, name) for name in names}


def write_report(result: FinetuneResult) -> None:
    tmp = result.report_path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(result.to_json(), indent=2) + "\n")
    os.replace(tmp, result.report_path)
