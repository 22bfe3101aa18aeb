# SPDX-License-Identifier: GPL-3.0-or-later
"""Carry a persona's albedo onto any rig (texture transfer) and make UV atlases with xatlas."""
