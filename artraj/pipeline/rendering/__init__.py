"""A small renderer for synthetic videos with ground truth (``artraj render``).

No OpenGL: the static scene is drawn with plane homographies
(:mod:`.scene`), the person as ray-cast capsules with a depth buffer
(:mod:`.body`), and the detector's view of occlusion is simulated
(:mod:`.detector`). :mod:`.renderer` puts a frame together.
"""
