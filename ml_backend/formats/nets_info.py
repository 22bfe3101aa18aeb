"""``facepersona_nets.json``: the sidecar of the exported ModelNet / TrackNet ONNX files.

Written by ``ml_backend.nets.export`` (torch), read here without torch by everything else: the
format and version, the three ONNX files and their sha256, the interface (image size, UV
size, blendshape names, the encoder's feature names), the training configuration and the
training record.  :func:`read_metadata` is the one reader: it validates the format, the version
and every file's hash; :func:`read_info` is its typed view.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import FormatError
from ..nets.config import upgrade_config

MODELS_DIR = Path(__file__).resolve().parents[1] / "models"
"""The shipped models folder."""
METADATA_FILE = "facepersona_nets.json"
NETS_FORMAT = "facepersona.nets"
NETS_VERSION = 1
ENCODER_KEY = "modelnet_encoder"
DECODER_KEY = "modelnet_decoder"
TRACKNET_KEY = "tracknet"
NET_KEYS = (ENCODER_KEY, DECODER_KEY, TRACKNET_KEY)
ENCODER_FILE = "modelnet_encoder.onnx"
DECODER_FILE = "modelnet_decoder.onnx"
TRACKNET_FILE = "tracknet.onnx"
TRACK_OUTPUTS = ("weights", "euler_rad", "translation_m", "sh")
DECODER_OUTPUTS = ("shape_identity_uv", "shape_blendshapes_uv", "albedo_uv", "albedo_dynamic_uv")
EXPORT_HINT = "export the nets with `facepersona train` (or `facepersona export CHECKPOINT`)"


@dataclass(frozen=True)
class NetsInfo:
    """The validated ``facepersona_nets.json`` of a models folder.

    ``trained`` is False when the training record says the nets were never trained (or has
    no steps), so callers can say plainly that results are the template prior.
    """

    models_dir: Path
    image_px: int
    uv_size: int
    blendshape_names: tuple[str, ...]
    template_id: str
    feature_names: tuple[str, ...]
    training: dict[str, Any]
    landmark_lift: bool = False
    """``NetDims.landmark_lift``: Delta_0^S is the decoder's output plus the landmark lift of the
    frames (``ml_backend.geometry.landmark_lift``), which the caller adds (see ``personalize``)."""
    files: dict[str, str] = field(default_factory=dict)
    """The ONNX file name of each net (``ENCODER_KEY``, ``DECODER_KEY``, ``TRACKNET_KEY``)."""

    @property
    def trained(self) -> bool:
        steps = self.training.get("steps")
        return isinstance(steps, int | float) and steps > 0

    def describe(self) -> str:
        """One line for logs and reports."""
        if "finetuned_steps" in self.training:
            base = int(self.training.get("base_steps", 0))
            return (
                f"fine-tuned nets from {self.models_dir} ({base} training + "
                f"{int(self.training['finetuned_steps'])} fine-tuning steps)"
            )
        if self.trained:
            return f"trained nets from {self.models_dir} ({int(self.training['steps'])} training steps)"
        return f"UNTRAINED nets from {self.models_dir} (no training record: they return the template prior)"


def sha256(path: Path) -> str:
    """The file's sha256 (hex), read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for chunk in iter(lambda: handle.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def has_nets(models_dir: Path | str = MODELS_DIR) -> bool:
    """Whether ``models_dir`` holds a ``facepersona_nets.json`` (ModelNet / TrackNet exported)."""
    return (Path(models_dir) / METADATA_FILE).is_file()


def read_metadata(models_dir: Path | str = MODELS_DIR) -> dict[str, Any]:
    """The models folder's JSON, validated (format, version, each net's file and its sha256);
    raises ``FormatError`` naming the file and the fix."""
    models_dir = Path(models_dir)
    path = models_dir / METADATA_FILE
    try:
        data = json.loads(path.read_text())
    except FileNotFoundError as error:
        raise FormatError(
            f"{path} is missing: no ModelNet / TrackNet in {models_dir}; {EXPORT_HINT}"
        ) from error
    except (OSError, UnicodeDecodeError, json.JSONDecodeError, RecursionError) as error:
        raise FormatError(f"{path} cannot be read ({error}); {EXPORT_HINT}") from error
    if not isinstance(data, dict) or data.get("format") != NETS_FORMAT or data.get("version") != NETS_VERSION:
        raise FormatError(f"{path}: expected {NETS_FORMAT} version {NETS_VERSION}; {EXPORT_HINT}")
    try:
        for key in NET_KEYS:
            name = data["files"][key]["file"]
            file = models_dir / name
            expected = data["sha256"][name]
            if not file.is_file() or sha256(file) != expected:
                raise FormatError(f"{file} is missing or does not match {METADATA_FILE}; {EXPORT_HINT}")
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as error:
        raise FormatError(f"{path}: missing or malformed field ({error}); {EXPORT_HINT}") from error
    return data


def read_info(models_dir: Path | str = MODELS_DIR) -> NetsInfo:
    """:func:`read_metadata` as a :class:`NetsInfo`; raises ``FormatError``."""
    models_dir = Path(models_dir)
    data = read_metadata(models_dir)
    try:
        files = data["files"]
        config = upgrade_config(data["config"], int(data["config_version"]))
        return NetsInfo(
            models_dir=models_dir,
            image_px=int(data["image_px"]),
            uv_size=int(data["uv_size"]),
            blendshape_names=tuple(str(n) for n in data["blendshape_names"]),
            template_id=str(data["template_id"]),
            feature_names=tuple(files[ENCODER_KEY]["outputs"]),
            training=dict(data.get("training") or {}),
            landmark_lift=bool(config["dims"]["landmark_lift"]),
            files={key: str(files[key]["file"]) for key in NET_KEYS},
        )
    except (KeyError, TypeError, ValueError, AttributeError, OverflowError, FormatError) as error:
        raise FormatError(
            f"{models_dir / METADATA_FILE}: missing or malformed field ({error}); {EXPORT_HINT}"
        ) from error
