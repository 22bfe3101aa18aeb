"""Non-skin parts the renderer masks out: eyeballs and the mouth interior (cavity + tongue).

Each part is a *polar cap*: a grid in (polar angle from a front pole, azimuth) over an
ellipsoid, open at the back (which is hidden inside the head).  Its UVs form a disk in a
corner of UV space that the MediaPipe skin layout leaves empty, so a part never shares texels
with skin: the parsing map T labels those disks EYES / MOUTH_INTERIOR and the albedo paints
iris, sclera and mouth colours there.  The eyeball's front pole is the pupil; azimuth 0 is
the subject's left (+X) and maps to +u, so an eye rotation visibly moves the painted iris.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

EYEBALL_RADIUS_M = 0.0120
"""Adult eyeball radius (axial length ~24 mm)."""
EYEBALL_LID_CLEARANCE_M = 0.0008
"""How far the eyeball surface sits behind the lid contour."""
EYE_CAP_MAX_POLAR = np.deg2rad(140.0)
EYE_CAP_RINGS = 16
CAP_SEGMENTS = 32
"""Azimuth steps of every cap (even, so the mirror of a segment is a segment)."""
EYE_UV_RADIUS = 0.080
EYE_UV_CENTER_LEFT = (0.905, 0.905)
EYE_UV_CENTER_RIGHT = (0.095, 0.905)
CAVITY_DEPTH_M = 0.030
"""How far the mouth cavity reaches behind the inner-lip contour."""
CAVITY_HALF_HEIGHT_M = 0.014
CAVITY_NARROW = 0.6
"""How much narrower than the slit the cavity is at its back (it never reaches past the mouth corners)."""
CAVITY_RINGS = 6
CAVITY_UV_CENTER = (0.065, 0.065)
CAVITY_UV_RADIUS = 0.055
TONGUE_HALF_AXES_M = (0.019, 0.026, 0.0075)
"""Tongue half width (X), half length (Y), half thickness (Z)."""
TONGUE_TIP_BEHIND_LIPS_M = 0.006
TONGUE_BELOW_SLIT_M = 0.009
TONGUE_CAP_MAX_POLAR = np.deg2rad(150.0)
TONGUE_RINGS = 10
TONGUE_UV_CENTER = (0.935, 0.065)
TONGUE_UV_RADIUS = 0.055


@dataclass(frozen=True)
class Part:
    """One part: positions ``(N, 3)`` meters, uv ``(N, 2)``, faces ``(M, 3)`` local indices,
    ``mirror_local (N,)`` the index of each vertex's mirror image *within the mirrored part*."""

    positions: np.ndarray
    uv: np.ndarray
    faces: np.ndarray
    mirror_local: np.ndarray


def polar_cap_grid(rings: int, segments: int, max_polar: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Polar angles ``(N,)``, azimuths ``(N,)`` and faces ``(M, 3)`` of a cap grid.

    Vertex 0 is the pole; then ``rings`` rings of ``segments`` vertices out to ``max_polar``.
    Faces wind counter-clockwise seen from outside the cap, looking at the pole.
    """
    polar = [0.0]
    azimuth = [0.0]
    for r in range(1, rings + 1):
        for s in range(segments):
            polar.append(max_polar * r / rings)
            azimuth.append(2.0 * np.pi * s / segments)
    faces = []
    for s in range(segments):
        faces.append((0, 1 + s, 1 + (s + 1) % segments))
    for r in range(1, rings):
        base, nxt = 1 + (r - 1) * segments, 1 + r * segments
        for s in range(segments):
            t = (s + 1) % segments
            faces.append((base + s, nxt + s, nxt + t))
            faces.append((base + s, nxt + t, base + t))
    return np.array(polar), np.array(azimuth), np.array(faces, dtype=np.int64)


def cap_mirror(rings: int, segments: int) -> np.ndarray:
    """Local mirror map of a cap through its X = const plane (azimuth -> pi - azimuth)."""
    mirror = [0]
    for r in range(rings):
        for s in range(segments):
            mirror.append(1 + r * segments + (segments // 2 - s) % segments)
    return np.array(mirror, dtype=np.int64)


def polar_cap(
    center: np.ndarray,
    half_axes: tuple[float, float, float],
    rings: int,
    max_polar: float,
    uv_center: tuple[float, float],
    uv_radius: float,
) -> Part:
    """An ellipsoidal cap with its pole toward -Y (the face's forward direction).

    ``center (3,)`` meters; ``half_axes`` (X, Y, Z) meters.  UV: a disk of ``uv_radius`` around
    ``uv_center``, radius proportional to the polar angle, azimuth 0 (+X) toward +u.
    """
    polar, azimuth, faces = polar_cap_grid(rings, CAP_SEGMENTS, max_polar)
    ax, ay, az = half_axes
    positions = np.asarray(center, float) + np.stack(
        [ax * np.sin(polar) * np.cos(azimuth), -ay * np.cos(polar), az * np.sin(polar) * np.sin(azimuth)],
        axis=1,
    )
    radius = uv_radius * polar / max_polar
    uv = np.asarray(uv_center) + np.stack([radius * np.cos(azimuth), radius * np.sin(azimuth)], axis=1)
    # The grid winds counter-clockwise around the pole seen from -Y: faces point outward.
    return Part(positions, uv, faces, cap_mirror(rings, CAP_SEGMENTS))


def eye_center(lid_loop_positions: np.ndarray, radius: float = EYEBALL_RADIUS_M) -> np.ndarray:
    """Eye rotation center ``(3,)`` meters from the lid contour ``(N, 3)``.

    X and Z: the contour's centroid.  Y: the sphere of ``radius`` through the contour points
    (median over the points within the radius in the frontal plane), pushed back by
    :data:`EYEBALL_LID_CLEARANCE_M`.
    """
    centroid = lid_loop_positions.mean(axis=0)
    planar = np.hypot(lid_loop_positions[:, 0] - centroid[0], lid_loop_positions[:, 2] - centroid[2])
    inside = planar < radius
    depth = lid_loop_positions[inside, 1] + np.sqrt(radius**2 - planar[inside] ** 2)
    return np.array([centroid[0], float(np.median(depth)) + EYEBALL_LID_CLEARANCE_M, centroid[2]])


def eyeball(center: np.ndarray, uv_center: tuple[float, float]) -> Part:
    """A spherical eyeball cap of :data:`EYEBALL_RADIUS_M` around ``center``."""
    r = EYEBALL_RADIUS_M
    return polar_cap(center, (r, r, r), EYE_CAP_RINGS, EYE_CAP_MAX_POLAR, uv_center, EYE_UV_RADIUS)


@dataclass(frozen=True)
class Cavity:
    """The mouth cavity: a tube from a copy of the inner-lip loop back to a closing vertex.

    ``source (N,)`` the skin lip-loop vertex each cavity vertex hangs from (the back vertex:
    the loop's first vertex), ``depth (N,)`` in [0, 1] (0 on the lips), ``lower (N,)`` 1 for the
    lower-lip half, 0.5 at the mouth corners and on the back vertex, 0 for the upper half.
    """

    part: Part
    source: np.ndarray
    depth: np.ndarray
    lower: np.ndarray


def mouth_cavity(
    skin_positions: np.ndarray, upper: np.ndarray, lower: np.ndarray, skin_mirror: np.ndarray
) -> Cavity:
    """Build the cavity behind the inner-lip contour (``upper``/``lower`` run right -> left corner)."""
    loop = np.concatenate([upper, lower[1:-1][::-1]])
    lower_flag = np.concatenate([np.zeros(len(upper)), np.ones(len(lower) - 2)])
    lower_flag[0] = lower_flag[len(upper) - 1] = 0.5
    base = skin_positions[loop]
    center = base.mean(axis=0)
    half_width = np.abs(base[:, 0] - center[0]).max()
    across = np.clip((base[:, 0] - center[0]) / half_width, -1.0, 1.0)
    vertical_sign = 1.0 - 2.0 * lower_flag  # +1 upper, -1 lower, 0 corners
    positions, uv, source, depth, lower_of = [], [], [], [], []
    count = len(loop)
    for k in range(CAVITY_RINGS + 1):
        f = k / CAVITY_RINGS
        width = 1.0 - CAVITY_NARROW * f
        x = center[0] + (base[:, 0] - center[0]) * width
        z = base[:, 2] * (1.0 - f) + center[2] * f
        z = z + vertical_sign * CAVITY_HALF_HEIGHT_M * np.sin(0.5 * np.pi * min(1.0, 2.0 * f)) * np.sqrt(
            np.clip(1.0 - across**2, 0.0, 1.0)
        ) * (1.0 - f**2)
        y = base[:, 1] + CAVITY_DEPTH_M * f
        positions.append(np.stack([x, y, z], axis=1))
        angle = 2.0 * np.pi * np.arange(count) / count
        rho = CAVITY_UV_RADIUS * (1.0 - f * CAVITY_RINGS / (CAVITY_RINGS + 1))
        uv.append(np.asarray(CAVITY_UV_CENTER) + rho * np.stack([np.cos(angle), np.sin(angle)], axis=1))
        source.append(loop)
        depth.append(np.full(count, f))
        lower_of.append(lower_flag)
    positions.append((center + np.array([0.0, CAVITY_DEPTH_M * 1.05, 0.0]))[None])
    uv.append(np.asarray(CAVITY_UV_CENTER)[None])
    source.append(loop[:1])
    depth.append(np.ones(1))
    lower_of.append(np.full(1, 0.5))
    faces = []
    for k in range(CAVITY_RINGS):
        a0, b0 = k * count, (k + 1) * count
        for i in range(count):
            j = (i + 1) % count
            faces.append((a0 + i, b0 + i, b0 + j))
            faces.append((a0 + i, b0 + j, a0 + j))
    back = (CAVITY_RINGS + 1) * count
    last = CAVITY_RINGS * count
    for i in range(count):
        faces.append((last + i, back, last + (i + 1) % count))
    # Local mirror: ring position of the mirror of each loop vertex.
    position_in_loop = {int(v): i for i, v in enumerate(loop)}
    loop_mirror = np.array([position_in_loop[int(skin_mirror[v])] for v in loop])
    mirror = np.concatenate([k * count + loop_mirror for k in range(CAVITY_RINGS + 1)] + [np.array([back])])
    part = Part(np.concatenate(positions), np.concatenate(uv), np.array(faces, dtype=np.int64), mirror)
    return Cavity(part, np.concatenate(source), np.concatenate(depth), np.concatenate(lower_of))


def tongue(upper: np.ndarray, lower: np.ndarray, skin_positions: np.ndarray) -> Part:
    """An ellipsoidal tongue cap lying in the lower half of the cavity, tip toward the lips."""
    slit = skin_positions[np.concatenate([upper, lower])]
    _ax, ay, _az = TONGUE_HALF_AXES_M
    center = np.array(
        [0.0, slit[:, 1].max() + TONGUE_TIP_BEHIND_LIPS_M + ay, slit[:, 2].mean() - TONGUE_BELOW_SLIT_M]
    )
    return polar_cap(
        center, TONGUE_HALF_AXES_M, TONGUE_RINGS, TONGUE_CAP_MAX_POLAR, TONGUE_UV_CENTER, TONGUE_UV_RADIUS
    )
