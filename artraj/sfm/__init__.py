"""Camera estimation by structure from motion (pycolmap) on the static scene.

This package is the only place that imports pycolmap; everything it returns is in this project's own
conventions and types (:mod:`artraj.sfm.conventions` converts at the boundary).

- :mod:`artraj.sfm.conventions`: COLMAP cameras and poses -> ``Intrinsics`` and ``T_cam_world``.
- :mod:`artraj.sfm.mask`: the person mask from the 2D keypoints.
- :mod:`artraj.sfm.stationary`: does the camera move at all?
- :mod:`artraj.sfm.interpolate`: poses for frames COLMAP did not register.
- :mod:`artraj.sfm.tracks`: corners tracked through the video (Lucas-Kanade).
- :mod:`artraj.sfm.keyframes`: the frames worth mapping, from the tracks.
- :mod:`artraj.sfm.track_sfm`: keyframes mapped by COLMAP, the other frames registered against the map.
- :mod:`artraj.sfm.colmap`: SIFT features, sequential matching and incremental mapping of every frame.
- :mod:`artraj.sfm.colmap_log`: the mapper's global bundle adjustment time, from COLMAP's log.
- :mod:`artraj.sfm.evaluate`: similarity alignment and pose errors against a truth.
"""
