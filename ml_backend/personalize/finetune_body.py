"""The frozen nets of ``train-personalization``: cached activations, targets, held-out scores (torch).

:class:`FrozenBody` freezes ModelNet's and TrackNet's bodies and caches their activations once,
so each fine-tuning step trains only the person-specific read-out (TrackNet's fully connected
layers, ModelNet's decoder heads and R_0^t).  :func:`frame_targets` turns analyzed frames into
the training targets, :func:`person_lift` adds the FaceMesh landmark lift ``personalize`` uses,
:func:`evaluate` scores held-out frames with the training renderer.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from ..errors import FormatError

LOG = logging.getLogger(__name__)

EYE_CORNERS = (33, 263)
"""FaceMesh's outer eye corners: the inter-ocular distance of the NME."""


def person_lift(joint: Any, body: FrozenBody, train: dict[str, Any]) -> Any:
    """(1, 3, U, U) FaceMesh-calibrated landmark lift of all training frames (what ``personalize``
    adds at run time); zero, with a warning, when the calibration cannot be read.  With the
    calibration, the training frames' landmark targets are debiased in place
    (``ml_backend.train.lift.debias_landmarks``); the held-out frames keep FaceMesh's own, so the
    reported NME stays comparable."""
    import torch

    from ..geometry.lift_calibration import load as load_calibration
    from ..train.lift import debias_landmarks

    body.tracknet_bank.index = torch.arange(len(train["images"]))
    with torch.no_grad():
        track = joint.tracknet(train["images"])
    try:
        calibration = load_calibration()
    except FormatError as error:
        LOG.warning("landmark lift skipped: %s", error)
        size = joint.face.uv_size
        return torch.zeros(1, 3, size, size)
    lift = joint.face.lift(
        track.weights[None], track.euler_rad, track.translation_m, train["landmarks468"][None], calibration
    )
    train["landmarks468"] = debias_landmarks(
        joint.face.lift,
        track.weights,
        track.euler_rad,
        track.translation_m,
        train["landmarks468"],
        torch.from_numpy(calibration.at(len(train["images"]))[0]),
    )
    return lift


def frame_targets(analysis: Any, positions: np.ndarray, image_px: int) -> dict[str, Any]:
    import cv2
    import torch

    from ..model.regions import NUM_REGIONS
    from ..runtime.nets import prepare_images

    scale = image_px / analysis.crops.shape[1]
    images = prepare_images(np.asarray(analysis.crops[positions]), image_px)
    lm468 = np.asarray(analysis.crop_landmarks[positions], np.float32) * scale
    parsing = np.stack(
        [
            cv2.resize(np.asarray(analysis.parsing[p]), (image_px, image_px), interpolation=cv2.INTER_NEAREST)
            for p in positions
        ]
    )
    onehot = np.eye(NUM_REGIONS, dtype=np.float32)[parsing].transpose(0, 3, 1, 2)
    return {
        "images": torch.from_numpy(images),
        "landmarks468": torch.from_numpy(np.ascontiguousarray(lm468)),
        "parsing": torch.from_numpy(np.ascontiguousarray(onehot)),
    }


class FrozenBody:
    """Freeze the nets' bodies and cache their activations, so a step trains only the last layers.

    Trainable: TrackNet's fully connected layers, ModelNet's two decoder heads (the 1 x 1 convs
    that emit every UV correction) and R_0^t.  Cached once: TrackNet's pooled ResNet features of
    every frame, and each decoder's last hidden map for the mean feature of the training
    frames.  While active, ``tracknet.encoder`` is a feature bank indexed by
    ``tracknet_bank.index`` and ModelNet ignores its input images (its persona is the training
    frames'); :meth:`restore` puts the real modules back for export.
    """

    def __init__(self, modelnet: Any, tracknet: Any, train_images: Any, all_images: Any) -> None:
        import torch
        from torch import nn

        from ..nets.modelnet import IMAGE_CENTER

        class Bank(nn.Module):
            def __init__(self, features: torch.Tensor) -> None:
                super().__init__()
                self.register_buffer("features", features)
                self.index: torch.Tensor | None = None

            def forward(self, images: torch.Tensor) -> torch.Tensor:
                assert self.index is not None and len(self.index) == images.shape[0]
                return self.features[self.index]

        class NoEncoder(nn.Module):
            def forward(self, images: torch.Tensor) -> tuple[torch.Tensor, ...]:
                return (images.new_zeros(images.shape[0], 1, 1, 1),)

        class CachedDecoder(nn.Module):
            def __init__(self, hidden: torch.Tensor, head: nn.Module) -> None:
                super().__init__()
                self.register_buffer("hidden", hidden)
                self.head = head

            def forward(self, features: tuple[torch.Tensor, ...]) -> torch.Tensor:
                return self.head(self.hidden)

        self.modelnet, self.tracknet = modelnet, tracknet
        self.saved = (
            tracknet.encoder,
            modelnet.encoder,
            modelnet.decoder.shape_decoder,
            modelnet.decoder.albedo_decoder,
        )
        with torch.no_grad():
            pooled = torch.cat([tracknet.encoder(chunk - IMAGE_CENTER) for chunk in all_images.split(8)])
            features = tuple(f.mean(0, keepdim=True) for f in encode_chunks(modelnet.encoder, train_images))
            hidden = []
            for decoder in (modelnet.decoder.shape_decoder, modelnet.decoder.albedo_decoder):
                head = decoder.head
                decoder.head = nn.Identity()
                try:
                    hidden.append(decoder(features))
                finally:
                    decoder.head = head
        self.tracknet_bank = Bank(pooled)
        tracknet.encoder = self.tracknet_bank
        modelnet.encoder = NoEncoder()
        modelnet.decoder.shape_decoder = CachedDecoder(hidden[0], self.saved[2].head)
        modelnet.decoder.albedo_decoder = CachedDecoder(hidden[1], self.saved[3].head)
        for p in [*modelnet.parameters(), *tracknet.parameters()]:
            p.requires_grad_(False)
        self.params = [
            *tracknet.fc.parameters(),
            *self.saved[2].head.parameters(),
            *self.saved[3].head.parameters(),
        ]
        self.params.append(modelnet.mean_albedo)
        for p in self.params:
            p.requires_grad_(True)

    def restore(self) -> None:
        """Put the real encoders and decoders back (their heads are the trained ones)."""
        self.tracknet.encoder, self.modelnet.encoder = self.saved[0], self.saved[1]
        self.modelnet.decoder.shape_decoder, self.modelnet.decoder.albedo_decoder = (
            self.saved[2],
            self.saved[3],
        )


def encode_chunks(encoder: Any, images: Any) -> tuple[Any, ...]:
    """ModelNet encoder over (F, 3, P, P) in chunks, summed per level then averaged later."""
    import torch

    parts = [encoder(chunk) for chunk in images.split(8)]
    return tuple(torch.cat([p[level] for p in parts]) for level in range(len(parts[0])))


def evaluate(joint: Any, body: FrozenBody, held: dict[str, Any], held_index: np.ndarray) -> dict[str, float]:
    """Held-out landmark NME (468 points, per inter-ocular distance) and photometric l2,1 error.

    ModelNet's corrections come from the training frames (cached in ``body``), TrackNet runs on
    each held-out frame; the persona is rendered by the training renderer (``JointModel``).
    """
    import torch

    from ..train import losses

    body.tracknet_bank.index = torch.as_tensor(held_index)
    with torch.no_grad():
        rec = joint.reconstruct(held["images"][None])
        photometric = float(losses.photometric_l21(rec.render.image, held["images"], rec.render.mask))
        predicted = rec.render.landmarks468.numpy()
    target = held["landmarks468"].numpy()
    iod = np.linalg.norm(target[:, EYE_CORNERS[0]] - target[:, EYE_CORNERS[1]], axis=1)
    nme = np.linalg.norm(predicted - target, axis=2).mean(1) / np.maximum(iod, 1e-6)
    return {"landmark_nme": float(nme.mean()), "photometric_l21": photometric}
