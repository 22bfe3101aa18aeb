# SPDX-License-Identifier: GPL-3.0-or-later
"""FacePersona for Blender: personalized face rigs and animation from a few video frames.

The Blender side only: UI, operators and Blender I/O.  All computation lives in
the bpy-free engine ``ml_backend`` (bundled as a wheel); torch is never imported
here — training runs in a separate backend Python process.
"""

from __future__ import annotations

from . import registration


def register() -> None:
    registration.register()


def unregister() -> None:
    registration.unregister()
