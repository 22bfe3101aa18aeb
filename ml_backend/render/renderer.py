"""The differentiable face renderer R(S~, n, R, gamma) of paper section 3.3 (torch + numba).

``FaceRenderer`` holds a mesh topology (faces, per-vertex UV, which faces count as face
skin, the UV parsing map T, landmark vertices) as buffers and renders batches of
camera-frame meshes with a UV albedo texture under SH lighting.  The z-buffer is numba
(:mod:`.raster`, not differentiable); barycentrics, interpolation, texture lookup and
shading are torch, so images are differentiable w.r.t. vertex positions (hence pose and
shape), the albedo texture and the SH coefficients, everywhere except across silhouette and
occlusion boundaries (ids are piecewise constant).  See docs/renderer.md.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as nnf

from ..errors import InputError
from ..model.camera import CROP_SIZE
from ..model.gradient_routing import scale_gradient
from ..model.regions import NUM_REGIONS, Region
from ..template import Template
from ..template.labels import SKIN
from .interpolate import (
    Fragments,
    fragments_from_ids,
    interpolate,
    perspective_barycentrics,
    sample_texture,
    scatter_image,
)
from .projection import intrinsics_tensor, project
from .raster import DEFAULT_RASTER_THREADS, rasterize
from .shading import NORMAL_EPS, sh_irradiance_packed, vertex_normals


@dataclass(frozen=True)
class RenderOutput:
    """Named outputs of :meth:`FaceRenderer.forward` (B images of H x W pixels).

    image: (B, 3, H, W) shaded albedo, composited over the background (0 or the given one).
    mask: (B, 1, H, W) the photometric mask M of eq. 4: pixels whose triangle is face skin
        (no background, eyeballs or mouth interior); not differentiable.
    coverage: (B, 1, H, W) 1 where any triangle is visible.
    parsing: (B, NUM_REGIONS, H, W) rendered parsing map R(S, n, T): per-region
        probabilities, bilinear samples of the one-hot UV map T (background pixels one-hot
        BACKGROUND); differentiable w.r.t. geometry through the barycentrics (not through
        visibility changes); None when the render was asked for none (``with_parsing``).
    depth: (B, 1, H, W) camera-frame depth in meters, 0 on background.
    tri_ids: (B, H, W) int64 visible triangle, -1 on background.
    albedo: (B, 3, H, W) unshaded texture samples (0 on background).
    shading: (B, 3, H, W) SH irradiance (0 on background).
    facing: (B, 1, H, W) cosine between the surface normal and the direction to the camera,
        1 facing it, near 0 at occlusion contours (grazing surfaces), 0 on background; not
        differentiable; None unless the render asked for it (``with_facing``).
    landmarks68: (B, 68, 2) pixels, or None when the renderer has no 68-landmark vertices.
    landmarks468: (B, 468, 2) pixels, or None.
    """

    image: torch.Tensor
    mask: torch.Tensor
    coverage: torch.Tensor
    parsing: torch.Tensor | None
    depth: torch.Tensor
    tri_ids: torch.Tensor
    albedo: torch.Tensor
    shading: torch.Tensor
    facing: torch.Tensor | None
    landmarks68: torch.Tensor | None
    landmarks468: torch.Tensor | None


class FaceRenderer(torch.nn.Module):
    """Rasterize-then-shade renderer for one mesh topology.

    Args:
        faces: (F, 3) int vertex indices, counter-clockwise seen from outside.
        uv: (V, 2) per-vertex Blender UV.
        mask_faces: (F,) bool, True for triangles inside the photometric mask M (face skin);
            None = all triangles.
        parsing_uv: (Ht, Wt) uint8 UV parsing map T of ``Region`` ids, or None.
        landmarks68, landmarks468: vertex indices of the projected landmarks, or None.
        size_px: square image side; intrinsics from ``ml_backend.model.camera.intrinsics``.
        raster_threads: numba threads of the z-buffer (see ``raster.DEFAULT_RASTER_THREADS``).
        device, dtype: of the buffers (and of the inputs ``forward`` expects).
    """

    def __init__(
        self,
        faces: np.ndarray,
        uv: np.ndarray,
        *,
        mask_faces: np.ndarray | None = None,
        parsing_uv: np.ndarray | None = None,
        landmarks68: np.ndarray | None = None,
        landmarks468: np.ndarray | None = None,
        size_px: int = CROP_SIZE,
        raster_threads: int = DEFAULT_RASTER_THREADS,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        super().__init__()
        faces = np.asarray(faces)
        uv = np.asarray(uv)
        if faces.ndim != 2 or faces.shape[1] != 3 or not np.issubdtype(faces.dtype, np.integer):
            raise InputError(f"FaceRenderer: faces must be (F, 3) integers, got {faces.shape} {faces.dtype}")
        if uv.ndim != 2 or uv.shape[1] != 2 or (faces.size and faces.max() >= uv.shape[0]):
            raise InputError(f"FaceRenderer: uv must be (V, 2) with one row per vertex, got {uv.shape}")
        if size_px <= 0:
            raise InputError(f"FaceRenderer: size_px must be positive, got {size_px}")
        self.size_px = size_px
        self.raster_threads = raster_threads
        self._faces_np = np.ascontiguousarray(faces, dtype=np.int64)
        self.register_buffer("faces", torch.as_tensor(self._faces_np, device=device))
        self.register_buffer("uv", torch.as_tensor(np.array(uv), device=device, dtype=dtype))
        if mask_faces is None:
            mask_faces = np.ones(len(faces), dtype=bool)
        mask_faces = np.asarray(mask_faces, dtype=bool)
        if mask_faces.shape != (len(faces),):
            raise InputError(f"FaceRenderer: mask_faces must be ({len(faces)},) bool, got {mask_faces.shape}")
        self.register_buffer("mask_faces", torch.as_tensor(mask_faces.copy(), device=device, dtype=dtype))
        if parsing_uv is None:
            onehot = torch.zeros(NUM_REGIONS, 1, 1, device=device, dtype=dtype)
            onehot[Region.SKIN] = 1.0
        else:
            parsing_uv = np.asarray(parsing_uv)
            if parsing_uv.ndim != 2 or parsing_uv.max() >= NUM_REGIONS:
                raise InputError(
                    f"FaceRenderer: parsing_uv must be (Ht, Wt) Region ids < {NUM_REGIONS}, got "
                    f"{parsing_uv.shape} max {parsing_uv.max()}"
                )
            labels = torch.as_tensor(parsing_uv.astype(np.int64), device=device)
            onehot = nnf.one_hot(labels, NUM_REGIONS).permute(2, 0, 1).to(dtype)
        self.register_buffer("parsing_onehot", onehot)
        for name, idx in (("landmarks68", landmarks68), ("landmarks468", landmarks468)):
            tensor = None
            if idx is not None:
                idx = np.asarray(idx, dtype=np.int64)
                if idx.ndim != 1 or idx.min() < 0 or idx.max() >= uv.shape[0]:
                    raise InputError(f"FaceRenderer: {name} must be (L,) vertex indices < {uv.shape[0]}")
                tensor = torch.as_tensor(idx.copy(), device=device)
            self.register_buffer(f"{name}_idx", tensor)
        self.register_buffer("k", intrinsics_tensor(size_px, device=torch.device(device), dtype=dtype))

    @classmethod
    def from_template(
        cls,
        template: Template,
        *,
        size_px: int = CROP_SIZE,
        raster_threads: int = DEFAULT_RASTER_THREADS,
        device: torch.device | str = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> FaceRenderer:
        """Renderer for ``ml_backend.template.load()``: M = skin faces, T = ``parsing_uv``, 68 + 468 landmarks."""
        return cls(
            template.faces,
            template.uv,
            mask_faces=template.face_part == SKIN,
            parsing_uv=template.parsing_uv,
            landmarks68=template.landmarks68,
            landmarks468=template.landmarks468,
            size_px=size_px,
            raster_threads=raster_threads,
            device=device,
            dtype=dtype,
        )

    def rasterize(self, vertices_cam_m: torch.Tensor) -> torch.Tensor:
        """Triangle ids (B, H, W) int64 (-1 background) of camera-frame vertices (B, V, 3) m."""
        screen = torch.cat([project(vertices_cam_m, self.k), vertices_cam_m[..., 2:3]], dim=-1)
        ids, _ = rasterize(
            screen.detach().cpu().numpy(),
            self._faces_np,
            self.size_px,
            self.size_px,
            threads=self.raster_threads,
        )
        return torch.from_numpy(ids).to(device=vertices_cam_m.device, dtype=torch.int64)

    def forward(
        self,
        vertices_cam_m: torch.Tensor,
        albedo_uv: torch.Tensor,
        sh: torch.Tensor,
        *,
        background: torch.Tensor | None = None,
        tri_ids: torch.Tensor | None = None,
        parsing_vertices_cam_m: torch.Tensor | None = None,
        albedo_detail_uv: torch.Tensor | None = None,
        detail_uv_gradient: float = 1.0,
        with_facing: bool = False,
        with_parsing: bool = True,
    ) -> RenderOutput:
        """Render a batch.

        Args:
            vertices_cam_m: (B, V, 3) posed vertices in the OpenCV camera frame, meters
                (see :func:`.pose.pose_to_camera`).
            albedo_uv: (B, 3, Ht, Wt) or (3, Ht, Wt) UV albedo in [0, 1] (row 0 = top).
            sh: (B, 27) SH coefficients (:mod:`.shading`).
            background: (B, 3, H, W) or (3, H, W) image to composite over, or None (black).
            tri_ids: (B, H, W) ids from :meth:`rasterize` to reuse (e.g. with fixed
                visibility in gradcheck); None rasterizes ``vertices_cam_m``.
            parsing_vertices_cam_m: (B, V, 3) the same vertices in value, through which the
                parsing map's gradient flows instead (training routes some of eq. 5's gradient
                elsewhere with it); None: ``vertices_cam_m``.  Visibility is always that of
                ``vertices_cam_m``.
            albedo_detail_uv: (B, 3, Ht, Wt) added to ``albedo_uv`` (the same size), sampled
                at the same pixels with the UV's gradient (so the geometry's) scaled by
                ``detail_uv_gradient``; the values and the texture gradients are unchanged.
            with_facing: also return ``RenderOutput.facing`` (one more interpolation per pixel).
            with_parsing: False skips the parsing map (``RenderOutput.parsing`` is None), for
                a caller that renders it elsewhere (:meth:`parsing_map`).

        Returns:
            :class:`RenderOutput`.
        """
        albedo_uv, tri_ids = self._checked_inputs(
            vertices_cam_m, albedo_uv, sh, tri_ids, parsing_vertices_cam_m, albedo_detail_uv
        )
        n_batch = albedo_uv.shape[0]
        shape = (n_batch, self.size_px, self.size_px)
        frags = fragments_from_ids(tri_ids)
        screen_xy = project(vertices_cam_m, self.k)
        bary, depth_m = perspective_barycentrics(screen_xy, vertices_cam_m[..., 2], self.faces, frags)

        normals = interpolate(vertex_normals(vertices_cam_m, self.faces), self.faces, frags, bary)
        normals = normals / torch.sqrt((normals * normals).sum(-1, keepdim=True) + NORMAL_EPS)
        shading = sh_irradiance_packed(normals, sh, frags.batch)
        uv_px = interpolate(self.uv, self.faces, frags, bary)
        if not with_parsing:  # an empty parsing plane keeps the one scatter below
            albedo_px = sample_texture(albedo_uv, uv_px, frags)
            parsing_px = albedo_px.new_empty(albedo_px.shape[0], 0)
        elif parsing_vertices_cam_m is None:
            albedo_px, parsing_px = self._sample_maps(albedo_uv, uv_px, frags)
        else:
            albedo_px = sample_texture(albedo_uv, uv_px, frags)
            parsing_px = self._parsing_samples(parsing_vertices_cam_m, frags)
        if albedo_detail_uv is not None:
            albedo_px = albedo_px + sample_texture(
                albedo_detail_uv, scale_gradient(uv_px, detail_uv_gradient), frags
            )
        color = albedo_px * shading

        if background is not None:
            background = background.to(color.dtype)
            if background.shape[-3:] != (3, *shape[1:]):
                raise InputError(f"background must be (B, 3, H, W) with H = W = {self.size_px}")
        # One scatter for every per-pixel output (cheaper than one per output, forward and backward).
        mask_px = self.mask_faces[frags.face].unsqueeze(1)
        ones = color.new_ones(frags.pixel.shape[0], 1)
        channels = [color, albedo_px, shading, parsing_px, depth_m.unsqueeze(1), mask_px, ones]
        if with_facing:
            channels.insert(-1, self._facing(vertices_cam_m, normals, frags, bary).to(color.dtype))
        planes = scatter_image(torch.cat(channels, dim=1), frags, shape)
        image, albedo, shading_image, parsing, depth, mask, *facing, coverage = planes.split(
            [c.shape[1] for c in channels], dim=1
        )
        if background is not None:
            image = image + (1.0 - coverage) * background
        return RenderOutput(
            image=image,
            mask=mask,
            coverage=coverage,
            parsing=_with_background_region(parsing, coverage) if with_parsing else None,
            depth=depth,
            tri_ids=tri_ids,
            albedo=albedo,
            shading=shading_image,
            facing=facing[0] if with_facing else None,
            landmarks68=None if self.landmarks68_idx is None else screen_xy[:, self.landmarks68_idx],
            landmarks468=None if self.landmarks468_idx is None else screen_xy[:, self.landmarks468_idx],
        )

    def _checked_inputs(
        self,
        vertices_cam_m: torch.Tensor,
        albedo_uv: torch.Tensor,
        sh: torch.Tensor,
        tri_ids: torch.Tensor | None,
        parsing_vertices_cam_m: torch.Tensor | None,
        albedo_detail_uv: torch.Tensor | None,
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """:meth:`forward`'s inputs checked: the albedo expanded to ``(B, 3, Ht, Wt)`` and the
        triangle ids (rasterized when not given)."""
        n_batch = self._check(vertices_cam_m, albedo_uv, sh)
        albedo_uv = (albedo_uv.unsqueeze(0) if albedo_uv.ndim == 3 else albedo_uv).expand(n_batch, -1, -1, -1)
        if albedo_detail_uv is not None and albedo_detail_uv.shape != albedo_uv.shape:
            raise InputError(
                f"albedo_detail_uv must be (B, 3, Ht, Wt) like the albedo {tuple(albedo_uv.shape)}, "
                f"got {tuple(albedo_detail_uv.shape)}"
            )
        if parsing_vertices_cam_m is not None and parsing_vertices_cam_m.shape != vertices_cam_m.shape:
            raise InputError(
                f"parsing_vertices_cam_m must match vertices_cam_m {tuple(vertices_cam_m.shape)}, "
                f"got {tuple(parsing_vertices_cam_m.shape)}"
            )
        if tri_ids is None:
            tri_ids = self.rasterize(vertices_cam_m)
        shape = (n_batch, self.size_px, self.size_px)
        if tuple(tri_ids.shape) != shape:
            raise InputError(f"tri_ids must be {shape}, got {tuple(tri_ids.shape)}")
        return albedo_uv, tri_ids

    def _facing(
        self, vertices_cam_m: torch.Tensor, normals: torch.Tensor, frags: Fragments, bary: torch.Tensor
    ) -> torch.Tensor:
        """(P, 1) per covered pixel: its unit normal ``normals (P, 3)`` dotted with the unit
        direction from its surface point to the camera (no gradient)."""
        with torch.no_grad():
            surface = interpolate(vertices_cam_m, self.faces, frags, bary)
            to_camera = -surface / torch.sqrt((surface * surface).sum(-1, keepdim=True) + NORMAL_EPS)
            return (normals * to_camera).sum(-1, keepdim=True)

    def parsing_map(self, vertices_cam_m: torch.Tensor) -> torch.Tensor:
        """The rendered parsing map R(S, n, T) alone, with the visibility of these vertices.

        For eq. 5 at a pose other than the image's (``LossWeights.parsing_at_refit_pose``): one
        rasterization and one texture lookup, no shading.

        Args:
            vertices_cam_m: (B, V, 3) posed vertices in the OpenCV camera frame, meters.

        Returns:
            (B, NUM_REGIONS, H, W) per-region probabilities, background pixels one-hot
            BACKGROUND; equal to ``forward(vertices_cam_m, ...).parsing``.
        """
        if vertices_cam_m.ndim != 3 or vertices_cam_m.shape[1:] != (self.uv.shape[0], 3):
            raise InputError(
                f"vertices must be (B, {self.uv.shape[0]}, 3) camera-frame meters, got "
                f"{tuple(vertices_cam_m.shape)}; pose them with ml_backend.render.pose.pose_to_camera"
            )
        n_batch = vertices_cam_m.shape[0]
        frags = fragments_from_ids(self.rasterize(vertices_cam_m))
        parsing_px = self._parsing_samples(vertices_cam_m, frags)
        ones = parsing_px.new_ones(frags.pixel.shape[0], 1)
        planes = scatter_image(
            torch.cat([parsing_px, ones], dim=1), frags, (n_batch, self.size_px, self.size_px)
        )
        return _with_background_region(planes[:, :NUM_REGIONS], planes[:, NUM_REGIONS:])

    def _parsing_samples(self, vertices_cam_m: torch.Tensor, frags: Fragments) -> torch.Tensor:
        """(P, NUM_REGIONS) the parsing map T at the covered pixels of ``frags``, with the
        barycentrics (so the gradient) of ``vertices_cam_m (B, V, 3)``."""
        bary, _ = perspective_barycentrics(
            project(vertices_cam_m, self.k), vertices_cam_m[..., 2], self.faces, frags
        )
        uv_px = interpolate(self.uv, self.faces, frags, bary)
        parsing = self.parsing_onehot.expand(vertices_cam_m.shape[0], -1, -1, -1)
        return sample_texture(parsing, uv_px, frags)

    def _sample_maps(
        self, albedo_uv: torch.Tensor, uv_px: torch.Tensor, frags: Fragments
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """Albedo (B, 3, Ht, Wt) and the parsing map T at the pixels' UV, in one lookup when their sizes match."""
        parsing = self.parsing_onehot.expand(albedo_uv.shape[0], -1, -1, -1)
        if parsing.shape[-2:] == albedo_uv.shape[-2:]:
            both = sample_texture(torch.cat([albedo_uv, parsing], dim=1), uv_px, frags)
            return both[:, :3], both[:, 3:]
        return sample_texture(albedo_uv, uv_px, frags), sample_texture(parsing, uv_px, frags)

    def _check(self, vertices: torch.Tensor, albedo: torch.Tensor, sh: torch.Tensor) -> int:
        if vertices.ndim != 3 or vertices.shape[1:] != (self.uv.shape[0], 3):
            raise InputError(
                f"vertices must be (B, {self.uv.shape[0]}, 3) camera-frame meters, got {tuple(vertices.shape)}; "
                "pose them with ml_backend.render.pose.pose_to_camera"
            )
        n_batch = vertices.shape[0]
        if (
            albedo.ndim not in (3, 4)
            or albedo.shape[-3] != 3
            or (albedo.ndim == 4 and albedo.shape[0] != n_batch)
        ):
            raise InputError(f"albedo must be (B, 3, Ht, Wt) or (3, Ht, Wt), got {tuple(albedo.shape)}")
        if sh.shape[0] != n_batch:
            raise InputError(f"SH coefficients must be ({n_batch}, 27), got {tuple(sh.shape)}")
        return n_batch


def _with_background_region(parsing: torch.Tensor, coverage: torch.Tensor) -> torch.Tensor:
    """(B, NUM_REGIONS, H, W) parsing samples with the uncovered pixels one-hot BACKGROUND."""
    background = torch.zeros(NUM_REGIONS, 1, 1, dtype=parsing.dtype, device=parsing.device)
    background[Region.BACKGROUND] = 1.0
    return parsing + (1.0 - coverage) * background
