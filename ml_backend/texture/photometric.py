"""The persona rendered into a source frame, and its photometric error there (numpy + cv2).

:func:`render_view` draws the persona at a view's pose and expression with its albedo (eq. 2 at
the view's weights) under the SH light that best explains the frame (a colour least-squares fit
over the visible face skin, so a texture is not blamed for the light).  :func:`photometric_error`
is the paper's Table 1 photo error: the mean RGB distance (L2 per pixel, [0, 1] units) between
render and frame over the pixels where face skin is visible and inside the front end's face
oval (so a texture is not rewarded for painting the background where the fit overshoots).  The path is image -> surface
(a z-buffer per pixel), the reverse of :mod:`.bake`'s surface -> image, so a bake is measured
by a different sampling than the one that made it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..model.parsing_regions import face_oval
from ..model.uvmap import sample_uv_map
from ..template.labels import SKIN
from ..template.mesh_ops import vertex_normals
from . import lighting
from .projection import (
    View,
    camera_vertices,
    landmark_mask,
    pixel_surface,
    project,
    triangle_ids,
)

MIN_SKIN_PIXELS = 200
"""Fewer visible skin pixels than this: the frame is not measured."""


@dataclass(frozen=True)
class RenderedView:
    """``image (H, W, 3)`` the persona over the frame (frame pixels where no face is drawn),
    ``skin (H, W)`` bool visible face-skin pixels, ``error`` the mean L2 over them (NaN when
    fewer than :data:`MIN_SKIN_PIXELS`)."""

    image: np.ndarray
    skin: np.ndarray
    error: float


def render_view(
    persona: object,
    view: View,
    albedo: np.ndarray | None = None,
    light: np.ndarray | None = None,
    fit_mask: np.ndarray | None = None,
) -> RenderedView:
    """The persona drawn into ``view`` with ``albedo (H, W, 3)`` (None: ``persona.albedo_at`` the
    view's weights), lit by ``light (27,)`` or (None) the frame's best SH light (module docstring),
    fitted over the visible face skin, or only where ``fit_mask (H, W)`` bool is also set (e.g.
    the pixels a segmentation calls the person's face, so hair does not bend the light)."""
    faces = np.asarray(persona.faces, np.int64)
    cam = camera_vertices(persona.evaluate(view.weights), view.rotation, view.translation)
    pixels = project(cam, view.size)
    ids = triangle_ids(pixels, cam[:, 2], faces, view.size)
    flat, tri, bary = pixel_surface(pixels, faces, ids)
    texture = persona.albedo_at(view.weights) if albedo is None else albedo
    uv = np.einsum("pk,pkc->pc", bary, np.asarray(persona.uv, np.float64)[faces[tri]])
    reflectance = sample_uv_map(texture, uv).astype(np.float64)
    normal = np.einsum("pk,pkc->pc", bary, vertex_normals(cam, faces)[faces[tri]])
    basis = lighting.sh_basis(normal / (np.linalg.norm(normal, axis=1, keepdims=True) + lighting.NORMAL_EPS))
    frame = np.asarray(view.image, np.float64).reshape(-1, 3)
    observed = frame[flat]
    part = getattr(persona, "face_part", None)
    skin = np.ones(len(flat), bool) if part is None else np.asarray(part)[tri] == SKIN
    if view.landmarks is not None:
        skin &= landmark_mask(view.landmarks, [face_oval()], ids.shape).ravel()[flat]
    out = frame.copy()
    skin_map = np.zeros(len(frame), bool)
    skin_map[flat[skin]] = True
    if skin.sum() < MIN_SKIN_PIXELS:
        return RenderedView(
            out.reshape(view.image.shape).astype(np.float32), skin_map.reshape(ids.shape), float("nan")
        )
    gamma = light
    if gamma is None:
        fit = skin if fit_mask is None else skin & np.asarray(fit_mask, bool).ravel()[flat]
        fit = fit if fit.sum() >= MIN_SKIN_PIXELS else skin
        gamma = lighting.fit_light(observed[fit], reflectance[fit], basis[fit], np.ones(int(fit.sum())))
    rendered = np.clip(reflectance * lighting.shading(basis, gamma), 0.0, 1.0)
    out[flat] = rendered
    error = float(np.linalg.norm(rendered[skin] - observed[skin], axis=1).mean())
    return RenderedView(out.reshape(view.image.shape).astype(np.float32), skin_map.reshape(ids.shape), error)


def photometric_error(persona: object, views: list[View], albedo: np.ndarray | None = None) -> np.ndarray:
    """``(len(views),)`` :attr:`RenderedView.error` of the persona in each view."""
    return np.array([render_view(persona, v, albedo).error for v in views])
