# SPDX-License-Identifier: GPL-3.0-or-later
"""Build persona and template objects in the scene."""
