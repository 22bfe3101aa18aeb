"""Corpus, composition (eq. 1 / 2 / 7 helpers) and the training loop: determinism, resume, logs."""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import torch

from ml_backend.errors import InputError
from ml_backend.nets.config import (
    ABLATION_ROWS,
    EQ5_AT_TRACKNET_POSE,
    CorpusConfig,
    NetDims,
    OptimConfig,
    TrainingConfig,
)
from ml_backend.template import SKIN, load, mesh_ops
from ml_backend.train.compose import (
    FaceModelTensors,
    corrected_blendshapes,
    frame_albedo,
    frame_shapes,
    personal_neutral,
    personalize,
)
from ml_backend.train.corpus import SyntheticCorpus
from ml_backend.train.geometry import deformation_gradients

TINY_DIMS = NetDims(
    image_px=64,
    model_channels=(8, 8, 8, 8, 8),
    decoder_channels=(8, 8, 8, 8, 8),
    track_widths=(8, 8, 16, 16),
    track_fc_hidden=16,
)


def tiny_config(stage1: int = 2, stage2: int = 1) -> TrainingConfig:
    """A CPU-cheap configuration for tests: 64 px, thin nets, 1 identity x 2 frames per step."""
    return TrainingConfig(
        dims=TINY_DIMS,
        corpus=CorpusConfig(frames_per_identity=2, source_px=96),
        optim=OptimConfig(
            stage1_steps=stage1,
            stage2_steps=stage2,
            identities_per_step=1,
            checkpoint_every=1,
            log_every=1,
            gradient_loss_blendshapes=4,
            bf16_autocast=False,
        ),
        seed=5,
    )


@pytest.fixture(scope="module")
def template():
    return load()


def test_corpus_is_deterministic_and_consistent(template) -> None:
    config = tiny_config()
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=11)
    a, b = corpus[3], corpus[3]
    np.testing.assert_array_equal(a.images, b.images)
    np.testing.assert_array_equal(a.identity.neutral, b.identity.neutral)
    other = SyntheticCorpus(template, config.corpus, config.dims, seed=12)[3]
    assert not np.allclose(a.images, other.images)
    assert a.images.shape == (2, 64, 64, 3) and a.images.min() >= 0.0 and a.images.max() <= 1.0
    assert a.parsing.shape == (2, 8, 64, 64)
    np.testing.assert_allclose(a.parsing.sum(1), 1.0, atol=1e-3)
    assert (a.landmarks68 > 0).all() and (a.landmarks68 < 64).all()  # the crop frames the face
    assert a.landmarks468.shape == (2, 468, 2)  # L_lm's targets: the MediaPipe vertices 0..467
    lm68_in_468 = [i for i, v in enumerate(template.landmarks68) if v < 468]
    index = [int(template.landmarks68[i]) for i in lm68_in_468]
    np.testing.assert_allclose(a.landmarks468[:, index], a.landmarks68[:, lm68_in_468], atol=1e-4)
    # ground truth follows eq. 1 with the personalized model
    deltas = a.identity.blendshapes - a.identity.neutral
    np.testing.assert_allclose(
        a.vertices[1], a.identity.neutral + np.tensordot(a.weights[1], deltas, 1), atol=1e-6
    )
    offset = a.identity.neutral - template.neutral
    assert 1e-4 < np.abs(offset).max() < 0.02  # a visible but face-sized identity change
    assert np.abs(a.euler_rad[:, 2]).max() <= math.radians(60.0) + 1e-6


def test_crop_render_parsing_targets_are_the_crop_renderers_map_of_the_true_face(template) -> None:
    """``parsing_target="crop_render"``: the same frames, and a parsing map that agrees with the
    warped one away from region edges, drawn where the true landmarks are (so eq. 5 is 0 for a
    renderer that draws the true face at the refitted pose, and the warped target is not)."""
    from ml_backend.render.pose import pose_to_camera
    from ml_backend.train import losses
    from ml_backend.train.pose_refit import refit_pose

    config = tiny_config()
    warped = SyntheticCorpus(template, config.corpus, config.dims, seed=11)[3]
    crop_corpus = SyntheticCorpus(
        template, replace(config.corpus, parsing_target="crop_render"), config.dims, seed=11
    )
    drawn = crop_corpus[3]
    np.testing.assert_array_equal(drawn.images, warped.images)
    np.testing.assert_array_equal(drawn.landmarks468, warped.landmarks468)
    np.testing.assert_allclose(drawn.parsing.sum(1), 1.0, atol=1e-3)
    disagree = (drawn.parsing.argmax(1) != warped.parsing.argmax(1)).mean()
    assert 0.0 < disagree < 0.03  # edges only
    renderer = crop_corpus.crop_renderer
    points = torch.from_numpy(drawn.vertices).double()
    euler, shift = refit_pose(
        points[:, renderer.landmarks468_idx],
        torch.from_numpy(drawn.euler_rad).double(),
        torch.from_numpy(drawn.translation_m).double(),
        torch.from_numpy(drawn.landmarks468).double(),
        renderer.k.double(),
    )
    with torch.no_grad():
        out = renderer(
            pose_to_camera(points, euler, shift).float(), torch.full((3, 2, 2), 0.5), torch.zeros(2, 27)
        )
    at_truth = float(losses.parsing_loss(out.parsing, torch.from_numpy(drawn.parsing)))
    warped_at_truth = float(losses.parsing_loss(out.parsing, torch.from_numpy(warped.parsing)))
    assert at_truth < 1e-3 < warped_at_truth
    with pytest.raises(InputError, match="parsing_target"):
        SyntheticCorpus(template, replace(config.corpus, parsing_target="blurred"), config.dims, seed=11)


def test_parsing_min_facing_leaves_the_contours_out_of_eq5(template) -> None:
    """The joint model renders ``facing`` when eq. 5 needs it, and leaving the contour pixels out
    lowers eq. 5 (they are part of its difference)."""
    with_contours, _ = _joint_gradients(template, "parsing", parsing_min_facing=0.0, **EQ5_AT_TRACKNET_POSE)
    without_contours, _ = _joint_gradients(
        template, "parsing", parsing_min_facing=0.3, **EQ5_AT_TRACKNET_POSE
    )
    assert 0.0 < without_contours < with_contours


def test_parsing_at_refit_pose_trains_the_shapes_at_the_pose_that_fits_the_landmarks(template) -> None:
    """``parsing_at_refit_pose``: eq. 5 is rendered at the landmark-refitted pose, which lines the
    untrained nets' face up with the targets better than TrackNet's pose does; it trains D_S and
    sends TrackNet nothing (its pose is the refit's, its weights' share is 0); the landmark
    terms reuse the same refit."""
    held = {"parsing_at_refit_pose": True, "parsing_refit_follows_shape": False}
    at_fit, fit_grads = _joint_gradients(template, "parsing", **held)
    at_net, net_grads = _joint_gradients(template, "parsing", **EQ5_AT_TRACKNET_POSE)
    assert 0.0 < at_fit < at_net
    assert fit_grads["tracknet"].abs().max() == 0 < net_grads["tracknet"].abs().max()
    assert fit_grads["shape_decoder"].abs().max() > 0
    refit_fit, _ = _joint_gradients(template, "landmark_refit", **held)
    refit_net, _ = _joint_gradients(template, "landmark_refit", **EQ5_AT_TRACKNET_POSE)
    assert refit_fit == pytest.approx(refit_net, rel=1e-6)
    with pytest.raises(InputError, match="set one of them"):
        _joint_gradients(template, "parsing", **held, parsing_min_facing=0.3)
    follows, follow_grads = _joint_gradients(template, "parsing")  # the default: the pose follows
    assert follows == pytest.approx(at_fit, rel=1e-6)  # the same pose, so the same value
    assert follow_grads["tracknet"].abs().max() == 0
    change = (follow_grads["shape_decoder"] - fit_grads["shape_decoder"]).norm()
    assert 0 < change < fit_grads["shape_decoder"].norm()
    with pytest.raises(InputError, match="needs parsing_at_refit_pose"):
        _joint_gradients(template, "parsing", parsing_at_refit_pose=False, parsing_refit_follows_shape=True)


def test_train_overrides_set_loss_and_corpus_fields_and_name_bad_ones() -> None:
    from ml_backend.cli.train import field_overrides
    from ml_backend.nets.config import LossWeights

    loss = field_overrides(
        LossWeights(), ["parsing_to_identity=0", "smoothness_includes_lift=false"], "--loss"
    )
    assert loss.parsing_to_identity == 0.0 and loss.smoothness_includes_lift is False
    corpus = field_overrides(CorpusConfig(), ["parsing_target=crop_render", "source_px=192"], "--corpus")
    assert (
        corpus.parsing_target == "crop_render"
        and corpus.source_px == 192
        and isinstance(corpus.source_px, int)
    )
    for bad, message in [
        ("nonsense=1", "NAME one of"),
        ("depth_range_m=1", "NAME one of"),  # a tuple field cannot be set this way
        ("source_px=big", "expected a number"),
        ("parsing_target=", "NAME one of"),
    ]:
        with pytest.raises(InputError, match=message):
            field_overrides(CorpusConfig(), [bad], "--corpus")
    with pytest.raises(InputError, match="true or false"):
        field_overrides(LossWeights(), ["smoothness_includes_lift=maybe"], "--loss")


def test_deformation_gradients_match_mesh_ops_and_are_rigid_invariant() -> None:
    gen = np.random.default_rng(0)
    rest = gen.random((6, 3)) * 0.05
    faces = np.array([[0, 1, 2], [1, 3, 2], [3, 4, 5]])
    inv = torch.as_tensor(mesh_ops.rest_frame_inverses(rest, faces))
    faces_t = torch.as_tensor(faces)
    rest_t = torch.as_tensor(rest)
    eye = torch.eye(3, dtype=torch.float64).expand(3, 3, 3)
    torch.testing.assert_close(deformation_gradients(rest_t, faces_t, inv), eye)
    torch.testing.assert_close(deformation_gradients(rest_t + 0.3, faces_t, inv), eye)  # translation-free
    angle = 0.4
    rot = np.array(
        [[math.cos(angle), -math.sin(angle), 0.0], [math.sin(angle), math.cos(angle), 0.0], [0, 0, 1.0]]
    )
    torch.testing.assert_close(
        deformation_gradients(rest_t @ torch.as_tensor(rot).T, faces_t, inv),
        torch.as_tensor(rot).expand(3, 3, 3),
    )
    deformed = rest + gen.normal(0.0, 0.01, rest.shape)
    expected = mesh_ops.deformation_gradients(rest, deformed, faces)
    torch.testing.assert_close(
        deformation_gradients(torch.as_tensor(deformed), faces_t, inv), torch.as_tensor(expected)
    )


def test_personalize_follows_eq1_eq2_and_ablation(template) -> None:
    config = tiny_config()
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    mean_albedo = torch.as_tensor(np.array(template.albedo)).permute(2, 0, 1)
    gen = torch.Generator().manual_seed(1)
    from ml_backend.nets.modelnet import Corrections

    k, u = template.num_blendshapes, 128
    corr = Corrections(
        shape0=torch.randn(1, 3, u, u, generator=gen) * 1e-3,
        shape=torch.randn(1, k, 3, u, u, generator=gen) * 1e-3,
        albedo0=torch.randn(1, 3, u, u, generator=gen) * 0.01,
        albedo=torch.randn(1, k, 3, u, u, generator=gen) * 0.01,
    )
    weights = torch.zeros(1, 2, k)
    weights[0, 1, 17] = 0.7
    model = personalize(corr, mean_albedo, face, ABLATION_ROWS["final"], 1)
    shapes = frame_shapes(model, face, weights)
    neutral = personal_neutral(model, face)
    torch.testing.assert_close(shapes[0], neutral[0])
    offsets = corrected_blendshapes(model, face) - face.neutral
    torch.testing.assert_close(shapes[1], neutral[0] + 0.7 * offsets[0, 17])
    # the corrections live inside the attention mask: outside it the blendshape is the template's
    outside = face.to_vertices(face.masks[17:18])[0, :, 0] == 0
    assert 100 < int(outside.sum()) < template.num_vertices
    torch.testing.assert_close(offsets[0, 17, outside], face.deltas[17, outside])
    assert not torch.allclose(offsets[0, 17, ~outside], face.deltas[17, ~outside])
    albedo = frame_albedo(model, face, weights)
    static = mean_albedo + corr.albedo0[0]
    torch.testing.assert_close(albedo[0], static)
    torch.testing.assert_close(albedo[1], static + 0.7 * corr.albedo[0, 17] * face.masks[17])
    prior = personalize(corr, mean_albedo, face, ABLATION_ROWS["A_prior"], 1)
    torch.testing.assert_close(personal_neutral(prior, face)[0], face.neutral)
    assert prior.dynamic.abs().max() == 0 and prior.local.abs().max() == 0
    shape_only = personalize(corr, mean_albedo, face, ABLATION_ROWS["B_blendshapes"], 1)
    torch.testing.assert_close(frame_albedo(shape_only, face, weights)[1], mean_albedo)
    assert not torch.allclose(personal_neutral(shape_only, face)[0], face.neutral)


def test_refit_terms_split_the_landmark_gradient(template) -> None:
    """With landmark_refit on, the plain L_lm trains the pose only and the refit term the shapes."""
    from ml_backend.train.compose import JointModel
    from ml_backend.train.corpus import collate
    from ml_backend.train.loop import build_nets

    config = tiny_config()
    modelnet, tracknet = build_nets(config, template)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    joint = JointModel(modelnet, tracknet, face, config.ablation, config.loss)
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=config.seed)
    batch = collate([corpus[0]], torch.device("cpu"))
    terms = joint(batch, gradient_blendshapes=[0])
    assert {"landmark", "landmark_refit", "pose_refit"} <= set(terms)
    decoder = [p for n, p in modelnet.named_parameters() if "shape" in n]
    assert decoder, "ModelNet has no shape decoder parameters to check"
    plain = torch.autograd.grad(terms["landmark"], decoder, retain_graph=True, allow_unused=True)
    assert all(g is None or not g.abs().any() for g in plain)
    refit = torch.autograd.grad(terms["landmark_refit"], decoder, retain_graph=True, allow_unused=True)
    assert any(g is not None and g.abs().any() for g in refit)
    # The refit pose explains the landmarks at least as well as TrackNet's own pose.
    assert terms["landmark_refit"].item() <= terms["landmark"].item() + 1e-9
    paper = JointModel(
        modelnet, tracknet, face, config.ablation, replace(config.loss, landmark_refit=0.0, pose_refit=0.0)
    )
    paper_terms = paper(batch, gradient_blendshapes=[0])
    assert "landmark_refit" not in paper_terms and "pose_refit" not in paper_terms
    assert paper_terms["landmark"].item() == pytest.approx(terms["landmark"].item(), rel=1e-4)


def test_the_landmark_lift_is_part_of_delta0(template) -> None:
    """NetDims.landmark_lift: Delta_0^S = D_S's output + the lift of the batch's landmarks."""
    from ml_backend.train.compose import JointModel
    from ml_backend.train.corpus import collate
    from ml_backend.train.loop import build_nets

    config = tiny_config()
    assert config.dims.landmark_lift
    modelnet, tracknet = build_nets(config, template)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    joint = JointModel(modelnet, tracknet, face, config.ablation, config.loss).eval()
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=config.seed)
    sample = corpus[0]
    batch = collate([sample], torch.device("cpu"))
    with torch.no_grad():
        rec = joint.reconstruct(batch.images, landmarks468=batch.landmarks468)
        with pytest.raises(InputError, match="pass the frames' 468 landmarks"):
            joint.reconstruct(batch.images)
    # Fresh heads output zero: Delta_0^S is the lift alone, and it moves the neutral toward the truth.
    truth = sample.identity.neutral - template.neutral
    lifted = rec.model.delta0[0].numpy()
    skin = template.vertex_part == SKIN
    assert np.abs(lifted).max() > 1e-4
    assert np.sqrt(((lifted - truth)[skin] ** 2).mean()) < np.sqrt((truth[skin] ** 2).mean())
    joint.fixed_lift = torch.zeros(1, 3, config.dims.uv_size, config.dims.uv_size)
    with torch.no_grad():
        fixed = joint.reconstruct(batch.images)
    assert fixed.model.delta0.abs().max() == 0
    prior = JointModel(modelnet, tracknet, face, ABLATION_ROWS["A_prior"], config.loss).eval()
    with torch.no_grad():
        assert prior.reconstruct(batch.images).model.delta0.abs().max() == 0


def test_eq6_smooths_what_modelnet_predicts_not_the_lift(template) -> None:
    """LossWeights.smoothness_includes_lift: eq. 6 on D_S's Delta_0^S alone (False) or on it plus the lift."""
    from ml_backend.train import losses
    from ml_backend.train.compose import JointModel
    from ml_backend.train.corpus import collate
    from ml_backend.train.loop import build_nets
    from ml_backend.train.loss_terms import loss_terms

    config = tiny_config()
    config = replace(config, loss=replace(config.loss, smoothness_includes_lift=False))
    modelnet, tracknet = build_nets(config, template)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    joint = JointModel(modelnet, tracknet, face, config.ablation, config.loss).eval()
    batch = collate(
        [SyntheticCorpus(template, config.corpus, config.dims, seed=config.seed)[0]], torch.device("cpu")
    )
    rec = joint.reconstruct(batch.images, landmarks468=batch.landmarks468)
    lift = rec.model.lift
    assert lift is not None and lift.abs().max() > 1e-4
    # Fresh heads predict zero: all of Delta_0^S is the lift, which eq. 6 leaves alone by default.
    assert torch.equal(rec.model.predicted_delta0(), torch.zeros_like(lift))
    terms = loss_terms(rec, batch, face, config.ablation, config.loss, [0])
    assert terms["laplacian"].item() == 0.0
    summed = loss_terms(
        rec, batch, face, config.ablation, replace(config.loss, smoothness_includes_lift=True), [0]
    )
    assert summed["laplacian"].item() == pytest.approx(losses.laplacian_smoothness(lift, face.edges).item())
    assert summed["laplacian"].item() > 0
    # With a non-zero prediction, eq. 6 sees exactly that prediction.
    with torch.no_grad():
        for p in modelnet.decoder.parameters():
            p.add_(0.01 * torch.randn_like(p))
    rec = joint.reconstruct(batch.images, landmarks468=batch.landmarks468)
    predicted = rec.model.delta0 - rec.model.lift
    assert predicted.abs().max() > 0
    value = loss_terms(rec, batch, face, config.ablation, config.loss, [0])["laplacian"]
    assert value.item() == pytest.approx(losses.laplacian_smoothness(predicted, face.edges).item(), rel=1e-5)
    assert value.requires_grad
    prior = JointModel(modelnet, tracknet, face, ABLATION_ROWS["A_prior"], config.loss).eval()
    with torch.no_grad():
        assert prior.reconstruct(batch.images).model.lift is None


def test_scale_gradient_keeps_the_value_and_scales_the_gradient() -> None:
    from ml_backend.model.gradient_routing import scale_gradient

    for scale in (0.0, 0.25, 1.0):
        x = torch.tensor([0.5, -2.0], requires_grad=True)
        y = scale_gradient(x, scale)
        assert torch.equal(y, x.detach())
        (grad,) = torch.autograd.grad((3.0 * y).sum() + 0.0 * x.sum(), x)
        assert torch.allclose(grad, torch.full_like(x, 3.0 * scale))


def test_dynamic_albedo_sends_the_weights_only_the_configured_gradient(template) -> None:
    """LossWeights.dynamic_albedo_to_weights: eq. 2's gradient into the weights is scaled, the render is not."""
    from ml_backend.train.compose import JointModel
    from ml_backend.train.corpus import collate
    from ml_backend.train.loop import build_nets

    config = tiny_config()
    modelnet, tracknet = build_nets(config, template)
    with torch.no_grad():  # fresh heads predict no dynamic albedo: give it some
        modelnet.decoder.albedo_decoder.head.bias.uniform_(-1.0, 1.0)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    corpus = SyntheticCorpus(template, config.corpus, config.dims, seed=config.seed)
    batch = collate([corpus[0]], torch.device("cpu"))
    head = [p for n, p in tracknet.named_parameters() if n.startswith("fc.2")]
    results = {}
    for scale in (0.0, 1.0):
        loss = replace(config.loss, dynamic_albedo_to_weights=scale)
        joint = JointModel(modelnet, tracknet, face, config.ablation, loss).eval()
        terms = joint(batch, gradient_blendshapes=[0])
        grads = torch.autograd.grad(terms["photometric"], head)
        results[scale] = (terms["photometric"].item(), torch.cat([g.flatten() for g in grads]))
    assert results[0.0][0] == pytest.approx(results[1.0][0], rel=1e-6)
    assert not torch.allclose(results[0.0][1], results[1.0][1])


def _joint_gradients(
    template, loss_name: str, **loss_overrides: float
) -> tuple[float, dict[str, torch.Tensor]]:
    """One corpus batch through a tiny JointModel: ``loss_name``'s value and its gradients per net part."""
    from ml_backend.train.compose import JointModel
    from ml_backend.train.corpus import collate
    from ml_backend.train.loop import build_nets

    config = tiny_config()
    torch.manual_seed(0)
    modelnet, tracknet = build_nets(config, template)
    with torch.no_grad():  # fresh heads predict no corrections: give them some
        for decoder in (modelnet.decoder.shape_decoder, modelnet.decoder.albedo_decoder):
            decoder.head.weight.normal_(0.0, 0.05)
            decoder.head.bias.uniform_(-0.5, 0.5)
    face = FaceModelTensors(template, config.dims, torch.device("cpu"))
    batch = collate(
        [SyntheticCorpus(template, config.corpus, config.dims, seed=config.seed)[0]], torch.device("cpu")
    )
    joint = JointModel(
        modelnet, tracknet, face, config.ablation, replace(config.loss, **loss_overrides)
    ).eval()
    terms = joint(batch, gradient_blendshapes=[0])
    parts = {
        "tracknet": list(tracknet.parameters()),
        "encoder": list(modelnet.encoder.parameters()),
        "shape_decoder": list(modelnet.decoder.shape_decoder.parameters()),
        "albedo_decoder": list(modelnet.decoder.albedo_decoder.parameters()),
    }
    flat = [p for ps in parts.values() for p in ps]
    grads = torch.autograd.grad(terms[loss_name], flat, allow_unused=True)
    out, i = {}, 0
    for name, ps in parts.items():
        out[name] = torch.cat(
            [
                (torch.zeros_like(p) if g is None else g).flatten()
                for p, g in zip(ps, grads[i : i + len(ps)], strict=True)
            ]
        )
        i += len(ps)
    return terms[loss_name].item(), out


@pytest.mark.parametrize(
    ("loss_name", "field", "kept", "changed"),
    # eq. 5's cases at TrackNet's pose, where it also trains TrackNet (at the refitted pose it
    # trains the shapes only, test_parsing_at_refit_pose_...)
    [
        # eq. 5 into the weights: ModelNet's shape gradient is the same, TrackNet's (weights) is not
        ("parsing", "parsing_to_weights", "shape_decoder", "tracknet"),
        # eq. 5 into the identity correction: TrackNet's gradient is the same, D_S's is not
        ("parsing", "parsing_to_identity", "tracknet", "shape_decoder"),
        # eq. 5 into the blendshape corrections: TrackNet's gradient is the same, D_S's is not
        ("parsing", "parsing_to_blendshapes", "tracknet", "shape_decoder"),
        # D_R into the shared encoder: D_R itself trains the same, the encoder differently
        ("photometric", "albedo_to_encoder", "albedo_decoder", "encoder"),
        # the albedo corrections' UV pull on the geometry: the albedo trains the same, the pose does not
        ("photometric", "albedo_correction_to_geometry", "albedo_decoder", "tracknet"),
        ("photometric", "albedo_correction_to_geometry", "albedo_decoder", "shape_decoder"),
    ],
)
def test_gradient_routing_scales_one_path_and_keeps_the_rest(
    template, loss_name: str, field: str, kept: str, changed: str
) -> None:
    """Each routing field of LossWeights: the loss value and the gradient of ``kept`` are those of
    the full gradient; ``changed`` still learns (non-zero) but differently."""
    pose = EQ5_AT_TRACKNET_POSE if loss_name == "parsing" else {}
    routed_value, routed = _joint_gradients(template, loss_name, **{field: 0.0}, **pose)
    full_value, full = _joint_gradients(template, loss_name, **{field: 1.0}, **pose)
    assert routed_value == pytest.approx(full_value, rel=1e-6)
    assert full[kept].abs().max() > 0
    assert torch.allclose(routed[kept], full[kept], rtol=1e-4, atol=1e-9)
    assert routed[changed].abs().max() > 0
    assert not torch.allclose(routed[changed], full[changed], rtol=1e-3, atol=1e-9)
