"""ModelNet and TrackNet: shapes, frame averaging, initial prior, config round trip."""

from __future__ import annotations

import dataclasses

import pytest
import torch

from ml_backend.errors import FormatError, InputError
from ml_backend.nets.config import NetDims, TrainingConfig
from ml_backend.nets.modelnet import ModelNet
from ml_backend.nets.tracknet import TrackNet

SMALL = NetDims(
    num_blendshapes=3,
    uv_size=32,
    image_px=32,
    model_channels=(8, 8, 8, 8, 8),
    decoder_channels=(8, 8, 8, 8, 8),
    track_widths=(8, 8, 16, 16),
    track_fc_hidden=16,
)


def _modelnet(seed: int = 0) -> ModelNet:
    torch.manual_seed(seed)
    net = ModelNet(SMALL, torch.rand(32, 32, 3))
    with torch.no_grad():  # give the zero-initialised heads some weights
        for decoder in (net.decoder.shape_decoder, net.decoder.albedo_decoder):
            decoder.head.weight.normal_(0.0, 0.1)
    return net.eval()


def test_modelnet_shapes_and_units() -> None:
    out = _modelnet()(torch.rand(2, 4, 3, 32, 32))
    assert out.shape0.shape == (2, 3, 32, 32)
    assert out.shape.shape == (2, 3, 3, 32, 32)
    assert out.albedo0.shape == (2, 3, 32, 32)
    assert out.albedo.shape == (2, 3, 3, 32, 32)
    assert out.shape0.abs().max() < 0.1  # meters: scaled by shape_scale_m


def test_modelnet_averages_frames_and_takes_any_n() -> None:
    net = _modelnet()
    frames = torch.rand(1, 3, 3, 32, 32, generator=torch.Generator().manual_seed(2))
    a = net(frames)
    b = net(frames[:, [2, 0, 1]])  # order of the frames does not matter
    torch.testing.assert_close(a.shape0, b.shape0, atol=1e-6, rtol=1e-5)
    one = net(frames[:, :1])
    repeated = net(frames[:, :1].repeat(1, 5, 1, 1, 1))  # N = 1 and N = 5 of the same frame
    torch.testing.assert_close(one.albedo, repeated.albedo, atol=1e-6, rtol=1e-5)
    assert not torch.allclose(a.shape0, one.shape0)  # the other frames do change the person


def test_untrained_modelnet_is_the_prior() -> None:
    torch.manual_seed(0)
    albedo = torch.rand(32, 32, 3)
    net = ModelNet(SMALL, albedo)
    out = net(torch.rand(1, 2, 3, 32, 32))
    for tensor in (out.shape0, out.shape, out.albedo0, out.albedo):
        assert tensor.abs().max() == 0.0
    torch.testing.assert_close(net.mean_albedo.permute(1, 2, 0), albedo)
    with pytest.raises(InputError):
        ModelNet(SMALL, torch.rand(16, 16, 3))
    with pytest.raises(InputError):
        net(torch.rand(1, 2, 3, 64, 64))


def test_tracknet_outputs() -> None:
    torch.manual_seed(0)
    net = TrackNet(SMALL)
    params = net(torch.rand(5, 3, 32, 32))
    assert params.weights.shape == (5, 3)
    assert params.euler_rad.shape == params.translation_m.shape == (5, 3)
    assert params.sh.shape == (5, 27)
    # Zero-initialised last layer: frontal, centered, neutral light, near-zero weights.
    torch.testing.assert_close(params.translation_m, torch.tensor([[0.0, 0.0, 1.2]]).expand(5, 3))
    assert params.euler_rad.abs().max() == 0.0
    assert params.sh.view(5, 3, 9)[:, :, 0].eq(SMALL.ambient_init).all()
    assert (params.weights > 0).all() and (params.weights < 0.1).all()
    with torch.no_grad():
        net.fc[-1].weight.normal_(0.0, 10.0)
    weights = net(torch.rand(5, 3, 32, 32)).weights
    assert (weights >= 0).all() and (weights <= 1).all() and weights.std() > 0.05
    with pytest.raises(InputError):
        net(torch.rand(5, 3, 64, 64))


def test_tracknet_is_a_resnet18() -> None:
    net = TrackNet(NetDims())
    convs = [m for m in net.encoder.modules() if isinstance(m, torch.nn.Conv2d) and m.kernel_size != (1, 1)]
    assert len(convs) == 17  # stem + 8 BasicBlocks x 2 (+ the FC layer = 18 weight layers)
    assert sum(isinstance(m, torch.nn.Linear) for m in net.fc) == 2


def test_training_step_changes_both_nets() -> None:
    torch.manual_seed(0)
    model, track = ModelNet(SMALL, torch.rand(32, 32, 3)), TrackNet(SMALL)
    params = list(model.parameters()) + list(track.parameters())
    before = [p.detach().clone() for p in params]
    opt = torch.optim.Adam(params, lr=1e-3)
    images = torch.rand(1, 2, 3, 32, 32)
    for _ in range(2):  # step 1 moves the zero-initialised heads, step 2 reaches the trunks
        opt.zero_grad()
        out = model(images)
        tp = track(images[0])
        loss = (out.shape0 - 0.001).square().mean() + (out.albedo - 0.1).square().mean()
        (loss + (tp.weights - 0.5).square().mean()).backward()
        opt.step()
    changed = sum(not torch.equal(a, b) for a, b in zip(before, params, strict=True))
    assert changed > len(params) // 2


def test_config_round_trip_and_validation() -> None:
    config = TrainingConfig()
    assert TrainingConfig.from_dict(config.to_dict()) == config
    data = config.to_dict()
    data["dims"]["surprise"] = 1
    with pytest.raises(FormatError):
        TrainingConfig.from_dict(data)
    data = config.to_dict()
    del data["loss"]["parsing"]
    with pytest.raises(FormatError):
        TrainingConfig.from_dict(data)
    with pytest.raises(dataclasses.FrozenInstanceError):
        config.seed = 1  # type: ignore[misc]
