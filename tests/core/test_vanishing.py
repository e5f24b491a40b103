"""The world's up for a stationary camera from the scene's vertical lines."""

from __future__ import annotations

import cv2
import numpy as np
from scipy.spatial.transform import Rotation

from artraj.core.camera import Intrinsics
from artraj.core.vanishing import vertical_from_images, vertical_from_segments
from tests.paths import TEST_DATA

DATA = TEST_DATA / "real"


def room_image(R, K, size=(960, 540), seed=0):
    """A grey image of a room's vertical edges (poles on a grid) and some horizontal clutter, seen by a
    camera of rotation R (world to camera; world y up) at the origin."""
    rng = np.random.default_rng(seed)
    w, h = size
    img = np.full((h, w), 200, np.uint8)
    def draw(a, b):
        pa, pb = R @ a, R @ b
        if pa[2] <= 0.1 or pb[2] <= 0.1:
            return
        ua, ub = K @ (pa / pa[2]), K @ (pb / pb[2])
        cv2.line(img, tuple(int(v) for v in ua[:2]), tuple(int(v) for v in ub[:2]), 40, 3, cv2.LINE_AA)
    for x in np.linspace(-4, 4, 9):
        for z in (4.0, 6.0, 8.0):
            draw(np.array([x, -1.5, z]), np.array([x, 1.5, z]))  # verticals
    for _ in range(15):  # clutter: random horizontal segments
        a = np.array([rng.uniform(-4, 4), rng.uniform(-1.5, 1.5), rng.uniform(4, 8)])
        d = np.array([np.cos(t := rng.uniform(0, np.pi)), 0.0, np.sin(t)])
        draw(a, a + 1.5 * d)
    return img


def test_vertical_vanishing_point_of_a_tilted_camera():
    K = np.array([[800.0, 0, 479.5], [0, 800.0, 269.5], [0, 0, 1]])
    intr = Intrinsics(960, 540, K)
    # world y up; the camera looks 20 degrees down and is rolled 6 degrees
    flip = np.diag([1.0, -1.0, 1.0])  # world y up -> camera y down
    R = Rotation.from_euler("zx", [6, -20], degrees=True).as_matrix() @ flip
    up_true = R @ np.array([0.0, 1.0, 0.0])
    rough = np.array([0.0, -1.0, 0.0])  # image up: 22 degrees from the truth
    est = vertical_from_images([room_image(R, K)], intr, rough)
    assert est.up is not None
    err = np.degrees(np.arccos(np.clip(est.up @ up_true, -1, 1)))
    assert err < 0.5, err
    assert est.segments >= 12


def test_no_lines_no_answer():
    intr = Intrinsics(960, 540, np.array([[800.0, 0, 479.5], [0, 800.0, 269.5], [0, 0, 1]]))
    est = vertical_from_segments(np.zeros((0, 4)), intr, np.array([0.0, -1.0, 0.0]))
    assert est.up is None
    flat = np.full((540, 960), 128, np.uint8)
    assert vertical_from_images([flat], intr, np.array([0.0, -1.0, 0.0])).up is None


def test_real_lab_view_against_its_calibration():
    """Pose2Sim's cam02 (the lab's cabinets, windows and poles): up from its frames against the
    Qualisys calibration's z."""
    from artraj.pipeline.pose2sim import read_qca

    cam = {c.name: c for c in read_qca(DATA / "pose2sim_Calib.qca.txt")}["cam02"]
    cap = cv2.VideoCapture(str(DATA / "pose2sim_cam02.mp4"))
    frames = []
    for i in range(60):
        ok, img = cap.read()
        assert ok
        if i % 20 == 0:
            frames.append(img)
    up_true = cam.R_cam_world @ np.array([0.0, 0.0, 1.0])
    rough = np.array([0.0, -1.0, 0.0])  # the image's up (the portrait video is upright)
    box = [(250, 250, 1000, 1450)] * len(frames)  # the two people
    est = vertical_from_images(frames, cam.intrinsics, rough, box)
    assert est.up is not None
    err = float(np.degrees(np.arccos(np.clip(est.up @ up_true, -1, 1))))
    assert err < 4.0, err  # measured 2.2; the image's own up is 18 degrees off, the mean spine 21
