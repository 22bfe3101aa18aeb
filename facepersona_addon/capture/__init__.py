# SPDX-License-Identifier: GPL-3.0-or-later
"""From the artist's video to a persona and a motion: analyze, personalize, train, track."""
