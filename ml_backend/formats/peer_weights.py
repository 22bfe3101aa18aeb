"""Blendshape weights another tracker read from the benchmark inputs (``facepersona.peer_weights`` v1).

A peer (MediaPipe's Face Landmarker, written by ``tools/peer_mediapipe.py``) tracks the same
frames the benchmarks track; the benches score its weights beside FacePersona's.  The file is a
zip of ``.npy`` members, never pickled:

* ``format.npy``, ``version.npy``, ``source.npy`` (0-d strings: what produced the weights);
* ``names.npy`` ``(K,)`` the peer's channel names (ARKit names where it has them);
* ``keys.npy`` ``(N,)`` item names: ``identity_<seed>`` for a frame folder of the expression
  set, ``clip_<stem>`` for a real clip;
* ``item_<i>.npy`` ``(T_i, K)`` float32 weights of item ``i`` per source frame (frame ``t`` of
  the folder or video at row ``t``), NaN rows where the peer found no face.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..errors import FacePersonaError, FormatError, InputError
from .npzio import ZIP_READ_ERRORS, atomic_write, read_npy_member, write_npy_member

PEER_FORMAT = "facepersona.peer_weights"
PEER_VERSION = 1
IDENTITY_PREFIX = "identity_"
CLIP_PREFIX = "clip_"


@dataclass(frozen=True)
class PeerWeights:
    """What the peer read: its channel ``names`` and ``items`` (key -> ``(T, K)`` weights)."""

    source: str
    names: tuple[str, ...]
    items: dict[str, np.ndarray] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for key, weights in self.items.items():
            if np.ndim(weights) != 2 or np.shape(weights)[1] != len(self.names):
                raise InputError(
                    f"peer weights {key!r}: need (T, {len(self.names)}) weights, got {np.shape(weights)}"
                )

    def for_channels(self, key: str, names: tuple[str, ...] | list[str]) -> np.ndarray:
        """``(T, len(names))`` weights of item ``key`` in the order of ``names``; channels the
        peer does not have are 0.  Raises :class:`InputError` when the peer has no such item."""
        if key not in self.items:
            raise InputError(f"the peer weights ({self.source}) have no {key!r}; rerun the peer on it")
        weights = self.items[key]
        out = np.zeros((len(weights), len(names)), np.float64)
        for column, name in enumerate(names):
            if name in self.names:
                out[:, column] = weights[:, self.names.index(name)]
        return out


def identity_key(seed: int | str) -> str:
    """The item key of the expression set's identity ``seed``."""
    return f"{IDENTITY_PREFIX}{seed}"


def clip_key(stem: str) -> str:
    """The item key of the real clip named ``stem``."""
    return f"{CLIP_PREFIX}{stem}"


def save(peer: PeerWeights, path: str | Path) -> Path:
    """Write ``peer`` atomically."""
    keys = list(peer.items)

    def write(handle) -> None:
        with zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED) as archive:
            write_npy_member(archive, "format.npy", np.array(PEER_FORMAT))
            write_npy_member(archive, "version.npy", np.array(PEER_VERSION))
            write_npy_member(archive, "source.npy", np.array(peer.source))
            write_npy_member(archive, "names.npy", np.array(peer.names, dtype=str))
            write_npy_member(archive, "keys.npy", np.array(keys, dtype=str))
            for i, key in enumerate(keys):
                write_npy_member(archive, f"item_{i}.npy", np.asarray(peer.items[key], np.float32))

    return atomic_write(path, write)


def _text(archive: zipfile.ZipFile, key: str, label: str) -> str:
    """The 0-d string member ``<key>.npy``."""
    value = read_npy_member(archive, f"{key}.npy", None, (), label)
    if value.dtype.kind != "U":
        raise FormatError(
            f"{label}: {key!r} is not a string; the file is damaged, rerun tools/peer_mediapipe.py"
        )
    return str(value)


def _strings(archive: zipfile.ZipFile, key: str, label: str) -> list[str]:
    """The 1-d string member ``<key>.npy``."""
    values = read_npy_member(archive, f"{key}.npy", None, (None,), label)
    if values.dtype.kind != "U" and values.size:
        raise FormatError(
            f"{label}: {key!r} is not a list of names; the file is damaged, rerun tools/peer_mediapipe.py"
        )
    return [str(v) for v in values]


def _read(archive: zipfile.ZipFile, label: str) -> PeerWeights:
    kind = _text(archive, "format", label)
    version = read_npy_member(archive, "version.npy", None, (), label)
    if kind != PEER_FORMAT or version.dtype.kind not in "iu" or int(version) != PEER_VERSION:
        raise FormatError(f"{label}: expected {PEER_FORMAT} v{PEER_VERSION}, found {kind} v{version}")
    source = _text(archive, "source", label)
    names = tuple(_strings(archive, "names", label))
    keys = _strings(archive, "keys", label)
    items = {
        key: read_npy_member(archive, f"item_{i}.npy", np.float32, (None, len(names)), label)
        for i, key in enumerate(keys)
    }
    return PeerWeights(source, names, items)


def load(path: str | Path) -> PeerWeights:
    """Read and validate a peer weights file (:class:`FormatError` names what is wrong)."""
    label = str(path)
    try:
        archive = zipfile.ZipFile(path)
    except (OSError, *ZIP_READ_ERRORS) as error:
        raise InputError(
            f"{label}: cannot read the peer weights ({error}); run tools/peer_mediapipe.py"
        ) from None
    try:
        with archive:
            return _read(archive, label)
    except FormatError:
        raise
    except FacePersonaError as error:
        raise FormatError(f"{label}: invalid peer weights: {error}") from None
    except ZIP_READ_ERRORS as error:
        raise FormatError(
            f"{label}: not readable peer weights ({type(error).__name__}: {error}); rerun tools/peer_mediapipe.py"
        ) from None
