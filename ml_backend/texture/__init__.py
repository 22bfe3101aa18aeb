"""The persona's texture from the person's frames (a persona that looks like the person).

:mod:`.projection` (where the surface lands in a frame, what the camera sees),
:mod:`.lighting` (numpy SH shading), :mod:`.bake` (frames -> UV albedo),
:mod:`.persona_texture` (track the frames, bake, swap the persona's map),
:mod:`.photometric` (the persona rendered into a frame; Table 1's photo error).  No torch.
"""
