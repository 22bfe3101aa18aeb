"""What every blendshape builder needs: the neutral geometry, landmark chains and weight fields.

Landmark indices are MediaPipe's (vertices 0..467 of the template).  "Left" is the subject's
left (+X).  All lengths in meters.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np

from ..geometry import TemplateGeometry
from ..mesh_ops import vertex_normals
from ..topology import unique_edges
from .fields import EdgeGraph, falloff, rotation_matrix, smoothstep

MIDLINE_BLEND_M = 0.012
"""Half width of the band around X = 0 where a Left shape fades out (Left + Right = 1 there)."""
JAW_HINGE_Y_M = 0.020
JAW_HINGE_Z_M = -0.005
"""The jaw hinge (temporomandibular joints) axis: along X through (Y, Z) in front of the ears."""
JAW_LINE_RISE_M = 0.010
"""How much higher the jaw/cheek boundary sits at the jaw angle than at the mouth corners."""
JAW_LINE_LATERAL_M = 0.067
JAW_BLEND_BELOW_M = 0.012
JAW_BLEND_ABOVE_M = 0.010
JAW_LIP_ZONE_M = 0.016
"""Geodesic distance from the inner lips within which the lip ratio decides the jaw weight."""
JAW_RATIO_LOW, JAW_RATIO_HIGH = 0.30, 0.70
REGION_SMOOTHING_STEPS = 3
CAVITY_FOLLOW_EXPONENT = 2.0
LIP_RATIO_SMOOTHING_STEPS = 2
JAW_HARMONIC_STEPS = 3000
"""Cavity rings follow their lip vertex by (1 - depth) ** this: the walls stay behind the skin."""
LID_GUARD_M = 0.008

MOUTH_CORNER_OUTER_L, MOUTH_CORNER_OUTER_R = 291, 61
MOUTH_CORNER_INNER_L, MOUTH_CORNER_INNER_R = 308, 78
UPPER_LIP_TOP, LOWER_LIP_BOTTOM = 0, 17
UPPER_LIP_OUTER_L = (267, 269, 270, 409)
LOWER_LIP_OUTER_L = (314, 405, 321, 375)
CHIN_TIP = 152
CHIN_BOSS = 199
NOSE_TIP = 1
NOSE_ALA_L = (358, 279, 327, 294, 331)
NOSE_SIDE_L = (437, 355, 429, 360, 344)
SUBNASALE = 2
BROW_L = (276, 283, 282, 295, 285, 300, 293, 334, 296, 336)
BROW_INNER_L = (285, 336, 296, 295)
BROW_OUTER_L = (300, 276, 283, 293)
GLABELLA = (9, 8, 168)
CHEEK_L = (425, 280, 411, 427, 436, 266, 330)
CHEEK_UPPER_L = (330, 347, 346, 280, 352, 329)
BUCCAL_L = (427, 411, 416, 434, 432, 430)
NASOLABIAL_L = (410, 322, 391, 393, 164)


class RigContext:
    """Neutral geometry plus cached fields; ``positions (V, 3)`` covers all parts."""

    def __init__(self, geometry: TemplateGeometry) -> None:
        self.geometry = geometry
        self.positions = geometry.positions
        self.num_vertices = len(self.positions)
        self.skin = geometry.skin
        self.num_skin = len(geometry.skin.positions)
        self.skin_positions = self.positions[: self.num_skin]
        self.graph = EdgeGraph(self.skin_positions, geometry.skin.faces)
        self.normals = vertex_normals(self.skin_positions, geometry.skin.faces)
        self._geodesic: dict[tuple[int, ...], tuple[np.ndarray, np.ndarray]] = {}

    # -- basic lookups -------------------------------------------------------------------
    def point(self, *landmarks: int) -> np.ndarray:
        """Mean position ``(3,)`` of some landmarks."""
        return self.skin_positions[list(landmarks)].mean(axis=0)

    def geodesic(self, sources: np.ndarray | tuple[int, ...] | list[int]) -> np.ndarray:
        """Geodesic distance ``(Vs,)`` over the skin from the nearest of ``sources``."""
        return self.geodesic_with_source(sources)[0]

    def geodesic_with_source(
        self, sources: np.ndarray | tuple[int, ...] | list[int]
    ) -> tuple[np.ndarray, np.ndarray]:
        """Geodesic distance ``(Vs,)`` and the nearest source vertex ``(Vs,)``."""
        key = tuple(int(s) for s in np.asarray(sources).ravel())
        if key not in self._geodesic:
            self._geodesic[key] = self.graph.geodesic(np.array(key))
        return self._geodesic[key]

    def left_side(self) -> np.ndarray:
        """Weight ``(Vs,)`` of the subject's left half: 1 for X > band, 0.5 on the midline."""
        return smoothstep(-MIDLINE_BLEND_M, MIDLINE_BLEND_M, self.skin_positions[:, 0])

    def region(
        self, landmarks: tuple[int, ...] | np.ndarray, radius: float, plateau: float = 0.0
    ) -> np.ndarray:
        """Falloff ``(Vs,)`` of the geodesic distance from ``landmarks`` over ``radius`` meters,
        relaxed by :data:`REGION_SMOOTHING_STEPS` neighbour averages (the distance to several
        sources has creases where the nearest source changes)."""
        return self.relax(falloff(self.geodesic(landmarks), radius, plateau), REGION_SMOOTHING_STEPS)

    def relax(self, field: np.ndarray, steps: int) -> np.ndarray:
        """``steps`` rounds of replacing each value ``(Vs,)`` by the mean of itself and its neighbours."""
        out = np.asarray(field, dtype=np.float64)
        count = np.bincount(self._edge_src, minlength=self.num_skin) + 1.0
        for _ in range(steps):
            total = out.copy()
            np.add.at(total, self._edge_src, out[self._edge_dst])
            out = total / count
        return out

    def harmonic(self, field: np.ndarray, fixed: np.ndarray, steps: int) -> np.ndarray:
        """Jacobi iterations of the graph Laplace equation ``(Vs,)``, keeping ``fixed`` values."""
        out = np.asarray(field, dtype=np.float64).copy()
        degree = np.bincount(self._edge_src, minlength=self.num_skin).astype(np.float64)
        free = ~fixed & (degree > 0)
        for _ in range(steps):
            mean = np.bincount(
                self._edge_src, weights=out[self._edge_dst], minlength=self.num_skin
            ) / np.maximum(degree, 1.0)
            out[free] = mean[free]
        return out

    @cached_property
    def _edges(self) -> np.ndarray:
        return unique_edges(self.geometry.skin.faces)

    @cached_property
    def _edge_src(self) -> np.ndarray:
        return np.concatenate([self._edges[:, 0], self._edges[:, 1]])

    @cached_property
    def _edge_dst(self) -> np.ndarray:
        return np.concatenate([self._edges[:, 1], self._edges[:, 0]])

    def away_from_lids(self, side: str) -> np.ndarray:
        """``(Vs,)``: 0 on the ``side`` eye's lid margins, 1 beyond :data:`LID_GUARD_M`, so brow
        and cheek motions do not drag the lid margins into the eyeball."""
        lids = np.concatenate([self.skin.lids[(side, "upper")], self.skin.lids[(side, "lower")]])
        return smoothstep(0.0, LID_GUARD_M, self.geodesic(lids))

    # -- lips ----------------------------------------------------------------------------
    @cached_property
    def inner_upper(self) -> np.ndarray:
        """Inner upper-lip contour without the mouth corners (right -> left)."""
        return self.skin.inner_lip_upper[1:-1]

    @cached_property
    def inner_lower(self) -> np.ndarray:
        """Inner lower-lip contour without the mouth corners (right -> left)."""
        return self.skin.inner_lip_lower[1:-1]

    @cached_property
    def lip_ratio(self) -> np.ndarray:
        """d_upper / (d_upper + d_lower) ``(Vs,)``, relaxed: 0 on the upper inner lip, 1 on the lower."""
        d_upper = self.geodesic(self.inner_upper)
        d_lower = self.geodesic(self.inner_lower)
        ratio = d_upper / np.maximum(d_upper + d_lower, 1e-9)
        # Relaxed: the ratio jumps from 0 to 1 across the few triangles at each mouth corner.
        return self.relax(ratio, LIP_RATIO_SMOOTHING_STEPS)

    @cached_property
    def jaw_weight(self) -> np.ndarray:
        """How rigidly each skin vertex follows the mandible ``(Vs,)`` in [0, 1].

        Near the lips the geodesic lip ratio decides (exactly 1 on the lower lip, 0 on the upper,
        about 0.5 at the corners); further away a jaw line from the mouth corners rising toward
        the jaw angle does, with a smooth band around it.
        """
        p = self.skin_positions
        corner_z = self.point(MOUTH_CORNER_OUTER_L, MOUTH_CORNER_OUTER_R)[2]
        corner_x = abs(self.point(MOUTH_CORNER_OUTER_L)[0])
        lateral = np.clip((np.abs(p[:, 0]) - corner_x) / (JAW_LINE_LATERAL_M - corner_x), 0.0, 1.0)
        line_z = corner_z + JAW_LINE_RISE_M * lateral
        by_line = smoothstep(line_z + JAW_BLEND_ABOVE_M, line_z - JAW_BLEND_BELOW_M, p[:, 2])
        by_ratio = smoothstep(JAW_RATIO_LOW, JAW_RATIO_HIGH, self.lip_ratio)
        d_lips = np.minimum(self.geodesic(self.inner_upper), self.geodesic(self.inner_lower))
        # Fixed: 0 on the upper inner lip and on the face above the jaw line, 1 on the lower inner
        # lip and below it, away from the lips.  In between (the lips, the mouth corners, the
        # band around the jaw line) the weight is harmonic, so it turns smoothly around the
        # mouth corners where the lips are joined.
        zone = d_lips < JAW_LIP_ZONE_M
        fixed = np.zeros(self.num_skin, dtype=bool)
        value = np.zeros(self.num_skin)
        fixed[self.inner_upper] = True
        fixed[self.inner_lower] = True
        value[self.inner_lower] = 1.0
        far_low, far_high = (by_line <= 0.0) & ~zone, (by_line >= 1.0) & ~zone
        fixed |= far_low | far_high
        value[far_high] = 1.0
        start = np.where(fixed, value, by_ratio)
        return self.harmonic(start, fixed, JAW_HARMONIC_STEPS)

    def jaw_motion(
        self, points: np.ndarray, open_angle: float = 0.0, yaw: float = 0.0, forward: float = 0.0
    ) -> np.ndarray:
        """Displacement ``(N, 3)`` of ``points`` under a rigid mandible motion.

        ``open_angle`` radians about the hinge axis (positive opens: chin down and back);
        ``yaw`` radians about the vertical through the hinge midpoint (positive: chin toward +X);
        ``forward`` meters along -Y.
        """
        hinge = np.array([0.0, JAW_HINGE_Y_M, JAW_HINGE_Z_M])
        rot = rotation_matrix(np.array([0.0, 0.0, 1.0]), -yaw) @ rotation_matrix(
            np.array([1.0, 0.0, 0.0]), open_angle
        )
        moved = (points - hinge) @ rot.T + hinge + np.array([0.0, -forward, 0.0])
        return moved - points

    # -- assembling a full displacement --------------------------------------------------
    def full(
        self,
        skin: np.ndarray,
        jaw: dict[str, float] | None = None,
        tongue: np.ndarray | None = None,
        eyes: dict[str, np.ndarray] | None = None,
    ) -> np.ndarray:
        """Displacement of every vertex ``(V, 3)`` from a skin displacement ``(Vs, 3)``.

        The cavity hangs from the inner-lip contour: a cavity vertex at depth f moves by
        ``(1 - f) ** CAVITY_FOLLOW_EXPONENT`` times its lip vertex's displacement plus ``f`` times the mandible motion
        (``jaw`` keyword arguments of :meth:`jaw_motion`) weighted by its lower-half flag.
        The tongue follows the mandible, plus ``tongue (Nt, 3)``.  ``eyes[side] (Ne, 3)``:
        eyeball displacements.
        """
        g = self.geometry
        out = np.zeros((self.num_vertices, 3))
        out[: self.num_skin] = skin
        cav = g.cavity
        cavity_points = self.positions[g.cavity_vertices]
        jaw_part = self.jaw_motion(cavity_points, **jaw) if jaw else np.zeros_like(cavity_points)
        out[g.cavity_vertices] = ((1.0 - cav.depth) ** CAVITY_FOLLOW_EXPONENT)[:, None] * skin[cav.source] + (
            cav.depth * cav.lower
        )[:, None] * jaw_part
        tongue_points = self.positions[g.tongue_vertices]
        out[g.tongue_vertices] = self.jaw_motion(tongue_points, **jaw) if jaw else 0.0
        if tongue is not None:
            out[g.tongue_vertices] += tongue
        for side, displacement in (eyes or {}).items():
            out[g.eye_vertices[side]] = displacement
        return out
