"""Part labels of ``vertex_part`` / ``face_part`` (uint8)."""

SKIN = 0
EYEBALL = 1
MOUTH_INTERIOR = 2
PART_NAMES = ("skin", "eyeball", "mouth_interior")
