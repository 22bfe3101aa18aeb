# SPDX-License-Identifier: GPL-3.0-or-later
"""Motion onto shape keys: apply, retarget, read back, Live Link Face CSV."""
