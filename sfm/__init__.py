"""Camera estimation by structure from motion (pycolmap) on the static scene.

This package is the only place that imports pycolmap; everything it returns is in this project's own
conventions and types (:mod:`sfm.conventions` converts at the boundary).

- :mod:`sfm.conventions`: COLMAP cameras and poses -> ``Intrinsics`` and ``T_cam_world``.
- :mod:`sfm.mask`: the person mask from the 2D keypoints.
- :mod:`sfm.stationary`: does the camera move at all?
- :mod:`sfm.interpolate`: poses for frames COLMAP did not register.
- :mod:`sfm.tracks`: corners tracked through the video (Lucas-Kanade).
- :mod:`sfm.keyframes`: the frames worth mapping, from the tracks.
- :mod:`sfm.track_sfm`: keyframes mapped by COLMAP, the other frames registered against the map.
- :mod:`sfm.colmap`: SIFT features, sequential matching and incremental mapping of every frame.
- :mod:`sfm.colmap_log`: the mapper's global bundle adjustment time, from COLMAP's log.
- :mod:`sfm.evaluate`: similarity alignment and pose errors against a truth.
"""
