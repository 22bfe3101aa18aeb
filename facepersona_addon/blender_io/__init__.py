# SPDX-License-Identifier: GPL-3.0-or-later
"""Bulk Blender I/O: numpy in, datablocks out (foreach_set everywhere, no per-element Python loops)."""
