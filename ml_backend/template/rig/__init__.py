"""The template's own rigging code: 56 blendshapes from landmark chains and distance falloffs.

:func:`~.build.build_blendshapes` is the entry point (build time only).
"""
