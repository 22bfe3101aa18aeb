"""bpy-free texture transfer onto any rig, and UV atlases for meshes that have none.

* :mod:`.alignment`: target -> persona similarity from marked landmarks or shared topology.
* :mod:`.sampling`: persona static and dynamic albedo -> maps in the target's UV layout.
* :mod:`.uv_atlas`: a new UV atlas with xatlas; checks on existing UV layers.
* :mod:`.raster`, :mod:`.closest`, :mod:`.mesh_checks`: UV rasterisation and overlap,
  closest points on triangles, manifold checks.

See docs/transfer.md.
"""

from .alignment import LANDMARK_NAMES, MIN_POINTS, Alignment, Similarity, align, fit_similarity
from .sampling import Background, Falloff, SourceSurface, TargetSurface, TransferResult, transfer_textures
from .uv_atlas import Atlas, check_existing_uv, generate_atlas

__all__ = [
    "LANDMARK_NAMES",
    "MIN_POINTS",
    "Alignment",
    "Atlas",
    "Background",
    "Falloff",
    "Similarity",
    "SourceSurface",
    "TargetSurface",
    "TransferResult",
    "align",
    "check_existing_uv",
    "fit_similarity",
    "generate_atlas",
    "transfer_textures",
]
