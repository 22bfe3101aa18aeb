"""Differentiable face renderer (paper section 3.3): pose, camera, SH shading, rasterization.

The z-buffer (``raster``) is numpy + numba and gives a triangle id per pixel; everything
differentiable (barycentrics, interpolation, texture lookup, shading) is recomputed in
torch from those ids (``interpolate``, ``shading``, ``renderer``).  Importing this package
imports neither torch nor numba: import the submodules you need.  See docs/renderer.md.
"""
