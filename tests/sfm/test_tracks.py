"""Corner tracks (artraj.sfm.tracks) on rendered planes with a known camera path, and keyframe selection (artraj.sfm.keyframes)."""

import numpy as np
import pytest

from artraj.sfm.keyframes import KeyframeOptions, select_keyframes
from artraj.sfm.tracks import TrackOptions, Tracks, track_video
from tests.sfm.planes_scene import camera_path, planes, render


@pytest.fixture(scope="module")
def scene():
    rng = np.random.default_rng(0)
    cams, world = camera_path(20, 480, 270, slide_m=0.8), planes(rng)
    return cams, [render(cams, world, f) for f in range(cams.n_frames)]


def _grey(img):
    return (img.astype(np.float32) @ np.array([0.114, 0.587, 0.299], np.float32)).astype(np.uint8)


def _epipolar_px(cams, a, b, xa, xb):
    """Distances (n,) of xb from the epipolar lines of xa, by the true cameras."""
    K = cams.intrinsics.K
    T_b_a = cams.T_cam_world[b] @ np.linalg.inv(cams.T_cam_world[a])
    R, t = T_b_a[:3, :3], T_b_a[:3, 3]
    tx = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]])
    F = np.linalg.inv(K).T @ tx @ R @ np.linalg.inv(K)
    ha, hb = np.c_[xa, np.ones(len(xa))], np.c_[xb, np.ones(len(xb))]
    lines = ha @ F.T
    return np.abs(np.sum(lines * hb, axis=1)) / np.linalg.norm(lines[:, :2], axis=1)


def test_tracks_follow_the_true_geometry(scene):
    """Tracks 19 frames apart (0.8 m of baseline) lie on the true epipolar lines to a fraction of a pixel."""
    cams, images = scene
    tracks = track_video(len(images), lambda f: (_grey(images[f]), None), TrackOptions(max_corners=400))
    assert tracks.counts().min() > 300
    ia, ib = tracks.common(0, 19)
    assert len(ia) > 100  # a third of the first frame's corners last the whole clip
    d = _epipolar_px(cams, 0, 19, tracks.xy_px[0][ia], tracks.xy_px[19][ib])
    assert np.median(d) < 0.3 and np.percentile(d, 95) < 1.5, np.percentile(d, [50, 95, 100])


def test_tracks_stay_out_of_the_mask(scene):
    """A masked band (the 'person') moving across the image never holds a track."""
    cams, images = scene
    W, H = cams.intrinsics.width, cams.intrinsics.height

    def mask(f):
        m = np.full((H, W), 255, np.uint8)
        x0 = 40 + 15 * f
        m[:, x0:x0 + 120] = 0
        return m

    tracks = track_video(len(images), lambda f: (_grey(images[f]), mask(f)), TrackOptions(max_corners=400))
    for f in range(tracks.n_frames):
        x = np.round(tracks.xy_px[f]).astype(int)
        assert (mask(f)[x[:, 1], x[:, 0]] > 0).all()
        assert len(x) > 200


def _synthetic_tracks(n_frames: int, flow_px: float, lifetime: int | None = None) -> Tracks:
    """500 tracks moving right by ``flow_px`` per frame; with ``lifetime`` each is replaced after that many frames."""
    rng = np.random.default_rng(0)
    start = rng.uniform([100, 100], [800, 440], (500, 2))
    ids, xy = [], []
    for f in range(n_frames):
        gen = 0 if lifetime is None else (np.arange(500) + f) // lifetime  # staggered ends
        ids.append(np.sort(np.arange(500) + 500 * gen))
        order = np.argsort(np.arange(500) + 500 * gen)
        xy.append((start + [flow_px * f, 0])[order])
    return Tracks(ids, xy, (960, 540))


def test_keyframes_by_flow():
    """At 2 px per frame, 2% of the diagonal (22.03 px) is crossed after 12 frames; the frame before is the keyframe."""
    keys = select_keyframes(_synthetic_tracks(100, 2.0), KeyframeOptions(max_flow=0.02, max_gap=50))
    gaps = np.diff(keys)
    assert keys[0] == 0 and keys[-1] == 99
    assert np.all(gaps == 11), keys


def test_keyframes_by_lost_tracks_and_gap():
    """Tracks living 20 frames: 70% shared is lost after 6 frames; a still view gets one every max_gap frames."""
    keys = select_keyframes(_synthetic_tracks(60, 0.0, lifetime=20), KeyframeOptions(min_shared=0.7, max_gap=30))
    assert np.all(np.diff(keys)[:-1] == 6), keys
    keys = select_keyframes(_synthetic_tracks(60, 0.0), KeyframeOptions(max_gap=10, min_keyframes=2))
    assert list(keys) == list(range(0, 60, 10)) + [59]
