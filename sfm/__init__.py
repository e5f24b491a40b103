"""Camera estimation by structure from motion (pycolmap) on the static scene.

This package is the only place that imports pycolmap (in :mod:`sfm.colmap`
and :mod:`sfm.evaluate`); everything it returns is in this project's own
conventions and types (:mod:`sfm.conventions` converts at the boundary).

- :mod:`sfm.conventions`: COLMAP cameras and poses -> ``Intrinsics`` and ``T_cam_world``.
- :mod:`sfm.mask`: the person mask from the 2D keypoints.
- :mod:`sfm.stationary`: does the camera move at all?
- :mod:`sfm.interpolate`: poses for frames COLMAP did not register.
- :mod:`sfm.colmap`: features, matching and incremental mapping.
- :mod:`sfm.evaluate`: similarity alignment and pose errors against a truth.
"""
