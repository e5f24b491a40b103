"""``artraj.sfm.colmap.scene_points``: the SfM points the root stage looks for a floor among."""

import numpy as np
import pycolmap

from artraj.sfm.colmap import scene_points


def test_the_floor_points_come_through_sfm(tmp_path):
    """The root stage's SfM points are read by artraj.sfm.colmap (pycolmap's one user): a model's points, the largest
    model's when there are several, None without a model."""
    assert scene_points(tmp_path / "nothing") is None
    for name, n in (("0", 3), ("1", 5)):
        rec = pycolmap.Reconstruction()
        for k in range(n):
            rec.add_point3D(np.array([k, 0.0, 1.0]), pycolmap.Track())
        (tmp_path / "sfm" / "models" / name).mkdir(parents=True)
        rec.write(str(tmp_path / "sfm" / "models" / name))
    pts = scene_points(tmp_path / "sfm")
    assert pts.shape == (5, 3) and sorted(pts[:, 0].tolist()) == [0, 1, 2, 3, 4]
