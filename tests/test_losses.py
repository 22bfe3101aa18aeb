"""Losses of paper eq. 3-8: known values, masking, ablation switches, no input mutation."""

from __future__ import annotations

import math

import pytest
import torch

from ml_backend.errors import InputError
from ml_backend.nets.config import ABLATION_ROWS, LossWeights
from ml_backend.train import losses


def _images(frames: int = 2, size: int = 8) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    gen = torch.Generator().manual_seed(0)
    image = torch.rand(frames, 3, size, size, generator=gen)
    target = torch.rand(frames, 3, size, size, generator=gen)
    mask = (torch.rand(frames, 1, size, size, generator=gen) > 0.3).float()
    return image, target, mask


def test_photometric_known_value_and_mask() -> None:
    image = torch.zeros(1, 3, 4, 4)
    target = torch.zeros(1, 3, 4, 4)
    target[:, 0] = 0.3
    target[:, 1] = 0.4  # per-pixel error norm 0.5 everywhere
    mask = torch.zeros(1, 1, 4, 4)
    mask[..., :2, :] = 1.0
    target[..., 2:, :] = 9.0  # outside the mask: must not count
    assert losses.photometric_l21(image, target, mask).item() == pytest.approx(0.5, abs=1e-5)


def test_photometric_empty_mask_and_zero_residual_gradient() -> None:
    image, _, _ = _images()
    image.requires_grad_(True)
    value = losses.photometric_l21(image, image.detach().clone(), torch.zeros(2, 1, 8, 8))
    assert value.item() == 0.0
    value = losses.photometric_l21(image, image.detach().clone(), torch.ones(2, 1, 8, 8))
    value.backward()
    assert torch.isfinite(image.grad).all()
    assert value.item() < 1e-3


def test_image_gradient_ignores_offsets_and_sees_edges() -> None:
    image, _, _ = _images()
    mask = torch.ones(2, 1, 8, 8)
    shifted = image + 0.2
    assert losses.photometric_l21(image, shifted, mask).item() == pytest.approx(0.2 * math.sqrt(3), rel=1e-4)
    assert losses.image_gradient_l21(image, shifted, mask).item() < 1e-3
    ramp = torch.arange(8.0).expand(1, 3, 8, 8) * 0.1
    flat = torch.zeros(1, 3, 8, 8)
    # x-gradient error norm 0.1 * sqrt(3) everywhere, y-gradient error 0: mean of the two.
    value = losses.image_gradient_l21(ramp, flat, torch.ones(1, 1, 8, 8))
    assert value.item() == pytest.approx(0.5 * 0.1 * math.sqrt(3), rel=1e-3)


def test_landmark_l2_known_value() -> None:
    pred = torch.zeros(1, 68, 2)
    target = torch.zeros(1, 68, 2)
    target[..., 0] = 12.8  # 0.1 of a 128 px image
    assert losses.landmark_l2(pred, target, 128).item() == pytest.approx(0.01, rel=1e-5)
    with pytest.raises(InputError):
        losses.landmark_l2(pred, target[:, :10], 128)


def test_parsing_loss_identical_and_disjoint() -> None:
    labels = torch.randint(0, 8, (2, 16, 16), generator=torch.Generator().manual_seed(1))
    onehot = torch.nn.functional.one_hot(labels, 8).permute(0, 3, 1, 2).float()
    assert losses.parsing_loss(onehot, onehot).item() < 1e-3
    wrong = torch.nn.functional.one_hot((labels + 1) % 8, 8).permute(0, 3, 1, 2).float()
    assert losses.parsing_loss(wrong, onehot).item() == pytest.approx(math.sqrt(2.0), rel=1e-4)
    # pixel weights: all ones change nothing, a zero frame drops out, a bad shape is named
    ones = torch.ones(2, 1, 16, 16)
    assert losses.parsing_loss(wrong, onehot, ones).item() == pytest.approx(math.sqrt(2.0), rel=1e-4)
    half = ones.clone()
    half[:, :, :8] = 0.0
    assert losses.parsing_loss(wrong, onehot, half).item() == pytest.approx(1.0, rel=1e-4)
    with pytest.raises(InputError, match="pixel weights"):
        losses.parsing_loss(wrong, onehot, torch.ones(2, 8, 16, 16))


def test_laplacian_rigid_translation_is_free() -> None:
    edges = torch.tensor([[0, 1], [1, 2], [0, 2]])
    shift = torch.tensor([0.001, -0.002, 0.003]).expand(1, 3, 3)
    assert losses.laplacian_smoothness(shift, edges).item() == pytest.approx(0.0, abs=1e-12)
    bump = torch.zeros(1, 3, 3)
    bump[0, 0, 2] = 0.001  # two of three edges see a 1 mm difference
    assert losses.laplacian_smoothness(bump, edges).item() == pytest.approx(2.0 / 3.0 * 1e-6, rel=1e-5)


def test_blendshape_gradient_loss() -> None:
    template = torch.eye(3).expand(4, 10, 3, 3)
    assert losses.blendshape_gradient_loss(template.unsqueeze(0).clone(), template).item() == 0.0
    corrected = template.unsqueeze(0).repeat(2, 1, 1, 1, 1)
    corrected[..., 0, 0] += 0.5
    assert losses.blendshape_gradient_loss(corrected, template).item() == pytest.approx(0.25)
    with pytest.raises(InputError):
        losses.blendshape_gradient_loss(template, template)


def test_regularizers() -> None:
    weights = torch.full((3, 56), 0.25)
    assert losses.weights_l1(weights).item() == pytest.approx(0.25)
    mono = torch.zeros(2, 27)
    mono.view(2, 3, 9)[:, :, 0] = 0.8
    # chroma term ~0; magnitude term lambda * ||gamma|| = 0.1 * 0.8 * sqrt(3)
    assert losses.lighting_regularizer(mono, 0.1).item() == pytest.approx(0.1 * 0.8 * math.sqrt(3), rel=1e-3)
    red = mono.clone()
    red.view(2, 3, 9)[:, 0, 0] += 0.3  # channel deviations (0.2, -0.1, -0.1)
    chroma = math.sqrt(0.2**2 + 2 * 0.1**2)
    assert losses.lighting_regularizer(red, 0.0).item() == pytest.approx(chroma, rel=1e-3)


def _terms() -> dict[str, torch.Tensor]:
    return {name: torch.tensor(float(i + 1)) for i, name in enumerate(losses.LOSS_TERMS)}


def test_total_loss_follows_weights_and_ablation() -> None:
    weights = LossWeights()
    terms = _terms()
    full = losses.total_loss(terms, weights, ABLATION_ROWS["final"])
    expected = sum(getattr(weights, n) * terms[n].item() for n in losses.LOSS_TERMS)
    assert full.item() == pytest.approx(expected, rel=1e-6)
    no_parsing = losses.total_loss(terms, weights, ABLATION_ROWS["C_albedo"])
    dropped = weights.parsing * terms["parsing"] + weights.blendshape_gradient * terms["blendshape_gradient"]
    assert no_parsing.item() == pytest.approx(expected - dropped.item(), rel=1e-6)
    stage2 = losses.total_loss(terms, weights, ABLATION_ROWS["final"], regularize=False)
    reg = weights.weights_l1 * terms["weights_l1"] + weights.lighting * terms["lighting"]
    assert stage2.item() == pytest.approx(expected - reg.item(), rel=1e-6)
    prior = dict(terms)
    del prior["laplacian"], prior["blendshape_gradient"], prior["parsing"]
    losses.total_loss(prior, weights, ABLATION_ROWS["A_prior"])  # shape terms are off in row A
    with pytest.raises(InputError):
        losses.total_loss(prior, weights, ABLATION_ROWS["final"])


def test_losses_do_not_mutate_inputs() -> None:
    image, target, mask = _images()
    copies = [t.clone() for t in (image, target, mask)]
    losses.photometric_l21(image, target, mask)
    losses.image_gradient_l21(image, target, mask)
    for before, after in zip(copies, (image, target, mask), strict=True):
        assert torch.equal(before, after)
    with pytest.raises(InputError):
        losses.photometric_l21(image, target[:, :, :4], mask)
