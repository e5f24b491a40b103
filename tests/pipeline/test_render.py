"""``artraj render``: the rendered frames, video, masks and keypoints against the truth."""

import argparse
import json
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from artraj.core.camera import Intrinsics, look_at
from artraj.core.skeleton import JOINTS, bone_lengths_from_positions
from artraj.pipeline import render
from artraj.pipeline.errors import InputError
from artraj.pipeline.formats import read_cameras, read_intrinsics, read_keypoints2d, read_motion, read_skeleton
from artraj.pipeline.rendering.body import HIDDEN_BY_BODY, HIDDEN_BY_SCENE, SEEN, draw_body, hidden_joints
from artraj.pipeline.rendering.renderer import upright
from artraj.pipeline.rendering.scene import Box, Scene, box_faces, draw_scene
from tests.paths import WALK_CLIP

WALK = WALK_CLIP
N = 8
ARGS = [str(WALK), "--camera", "orbit90", "--frames", str(N), "--start", "60", "--size", "960x540",
        "--noise-px", "2", "--missing", "0", "--hidden-drop", "1", "--seed", "3"]


def main(argv: list[str]) -> int:
    """``artraj render ...`` as the CLI runs it (InputError -> exit 2), without importing every other command."""
    assert argv[0] == "render"
    p = argparse.ArgumentParser(prog="artraj render")
    render.add_arguments(p)
    try:
        return render.run(p.parse_args(argv[1:]))
    except InputError as e:
        print(f"artraj render: error: {e}", file=sys.stderr)
        return 2


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    out = tmp_path_factory.mktemp("render") / "run"
    assert main(["render", *ARGS, "--out", str(out)]) == 0
    return out


def _hidden(run: Path) -> np.ndarray:
    """(F, 15) bool: joints the renderer found hidden (by the body or the scene)."""
    return _hidden_codes(run) > 0


def _hidden_codes(run: Path) -> np.ndarray:
    doc = json.loads((run / "truth" / "hidden.json").read_text())
    assert doc["joints"] == list(JOINTS)
    return np.array([f["hidden"] for f in doc["frames"]], int)


def _mask(run: Path, f: int) -> np.ndarray:
    m = cv2.imread(str(run / "truth" / "masks" / f"{f:06d}.png"), cv2.IMREAD_GRAYSCALE)
    return m > 127


def test_writes_frames_video_and_truth(run):
    assert sorted(p.name for p in (run / "frames").iterdir()) == [f"{f:06d}.jpg" for f in range(N)]
    cap = cv2.VideoCapture(str(run / "video.mp4"))
    n, shape = 0, None
    while True:
        ok, img = cap.read()
        if not ok:
            break
        n, shape = n + 1, img.shape
    assert n == N and shape == (540, 960, 3)
    intr = read_intrinsics(run / "intrinsics.json")
    cams = read_cameras(run / "truth" / "cameras.json")
    truth = read_motion(run / "truth" / "motion.json")
    assert (intr.width, intr.height) == (960, 540) and np.allclose(intr.K, cams.intrinsics.K)
    assert cams.units == "m" and cams.n_frames == N and truth.joints == JOINTS
    skel = read_skeleton(run / "truth" / "skeleton.json")
    lengths = np.array([skel.length(j) if j != "pelvis" else 0.0 for j in JOINTS])
    np.testing.assert_allclose(lengths[1:], bone_lengths_from_positions(truth.positions_world)[1:], atol=2e-6)
    # no stage output is faked: the camera, root and limb stages have everything still to do
    for name in ("cameras.json", "root.json", "motion.json", "skeleton.json"):
        assert not (run / name).exists()


def test_cameras_are_upright(run):
    """The image y axis points down the world (a picture from a real camera, not upside down)."""
    cams = read_cameras(run / "truth" / "cameras.json")
    assert np.all(cams.T_cam_world[:, 1, :3] @ [0, 1, 0] < -0.9)
    truth = read_motion(run / "truth" / "motion.json")
    uv = cams.project(truth.positions_world)
    assert np.all(uv[:, JOINTS.index("head"), 1] < uv[:, JOINTS.index("l_ankle"), 1])


def test_keypoints_are_the_projected_truth_within_the_noise(run):
    kp = read_keypoints2d(run / "keypoints2d.json")
    cams = read_cameras(run / "truth" / "cameras.json")
    truth = read_motion(run / "truth" / "motion.json")
    hidden = _hidden(run)
    uv = cams.project(truth.positions_world)
    inside = (uv[..., 0] >= 0) & (uv[..., 0] <= 959) & (uv[..., 1] >= 0) & (uv[..., 1] <= 539)
    seen = kp.seen
    # --missing 0 and --hidden-drop 1: exactly the hidden and out-of-image joints are null
    # (a joint within a few pixels of the border may fall either way with the noise)
    clear = inside & ~hidden
    assert np.all(seen[clear] | ~inside[clear])
    assert not seen[hidden].any()
    err = np.linalg.norm(kp.points_px - uv, axis=-1)[seen]
    assert seen.sum() > 0.75 * seen.size
    rms = np.sqrt(np.mean(err**2))
    assert 2.0 < rms < 3.6  # 2 px per axis: 2.83 px expected
    assert err.max() < 10.0
    assert np.all((kp.scores[seen] > 0) & (kp.scores[seen] <= 1))


def test_masks_cover_the_visible_joints(run):
    cams = read_cameras(run / "truth" / "cameras.json")
    truth = read_motion(run / "truth" / "motion.json")
    hidden = _hidden(run)
    uv = np.round(cams.project(truth.positions_world)).astype(int)
    hits, total = 0, 0
    for f in range(N):
        m = _mask(run, f)
        assert 0.02 < m.mean() < 0.4  # a person, not the whole frame
        for j in range(len(JOINTS)):
            u, v = uv[f, j]
            if hidden[f, j] or not (0 <= u < 960 and 0 <= v < 540):
                continue
            total += 1
            hits += m[v, u]
    assert total > 0.7 * N * len(JOINTS) and hits == total


def test_hidden_joints_are_behind_the_body_or_the_scene(run):
    """At its true pixel, a joint hidden by the body has the person drawn, one hidden by the scene has not."""
    cams = read_cameras(run / "truth" / "cameras.json")
    truth = read_motion(run / "truth" / "motion.json")
    codes = _hidden_codes(run)
    uv = np.round(cams.project(truth.positions_world)).astype(int)
    assert (codes == HIDDEN_BY_BODY).sum() >= 3
    for f in range(N):
        m = _mask(run, f)
        for j in np.nonzero(codes[f])[0]:
            u, v = uv[f, j]
            assert m[v, u] == (codes[f, j] == HIDDEN_BY_BODY), (f, JOINTS[j])


def test_occlusion_is_tested_at_the_frames_own_projection():
    """render_frame projects the joints with the frame's camera (not the first frame's)."""
    from artraj.core.synthetic import CameraKind, SceneOptions
    from artraj.pipeline.mocap import load_mocap
    from artraj.pipeline.rendering.renderer import make_rendered_scene, render_frame

    opts = SceneOptions(camera=CameraKind.ORBIT90, n_frames=10, start_frame=60, width=320, height=180)
    scene = make_rendered_scene(load_mocap(WALK), np.random.default_rng(0), opts)
    fr = render_frame(scene, Scene((), (), ()), 9)
    np.testing.assert_allclose(fr.uv_px, scene.cameras.project(scene.motion.positions_world)[9], atol=1e-6)
    ys, xs = np.nonzero(fr.mask)
    assert xs.min() - 5 <= fr.uv_px[:, 0].min() and fr.uv_px[:, 0].max() <= xs.max() + 5


def test_frames_have_features_outside_the_person(run):
    sift = cv2.SIFT_create()
    for f in (0, N - 1):
        img = cv2.imread(str(run / "frames" / f"{f:06d}.jpg"), cv2.IMREAD_GRAYSCALE)
        background = (~_mask(run, f)).astype(np.uint8) * 255
        assert len(sift.detect(img, background)) > 1000


def test_consecutive_frames_match(run):
    """SIFT matches between frames 0 and 1 (13 degrees apart on this short orbit) fit the true relative pose."""
    cams = read_cameras(run / "truth" / "cameras.json")
    sift = cv2.SIFT_create()
    imgs = [cv2.imread(str(run / "frames" / f"{f:06d}.jpg"), cv2.IMREAD_GRAYSCALE) for f in (0, 1)]
    masks = [(~_mask(run, f)).astype(np.uint8) * 255 for f in (0, 1)]
    (k0, d0), (k1, d1) = (sift.detectAndCompute(i, m) for i, m in zip(imgs, masks))
    pairs = [a for a, b in cv2.BFMatcher().knnMatch(d0, d1, k=2) if a.distance < 0.7 * b.distance]
    p0 = np.array([k0[a.queryIdx].pt for a in pairs])
    p1 = np.array([k1[a.trainIdx].pt for a in pairs])
    T = cams.T_cam_world[1] @ np.linalg.inv(cams.T_cam_world[0])
    R, t = T[:3, :3], T[:3, 3]
    Kinv = np.linalg.inv(cams.intrinsics.K)
    E = np.array([[0, -t[2], t[1]], [t[2], 0, -t[0]], [-t[1], t[0], 0]]) @ R
    Fm = Kinv.T @ E @ Kinv
    h0, h1 = np.c_[p0, np.ones(len(p0))], np.c_[p1, np.ones(len(p1))]
    lines = h0 @ Fm.T
    dist = np.abs(np.sum(lines * h1, 1)) / np.linalg.norm(lines[:, :2], axis=1)
    assert len(pairs) > 300
    assert np.mean(dist < 2.0) > 0.9


def test_rendering_is_deterministic(run, tmp_path):
    again = tmp_path / "again"
    assert main(["render", *ARGS, "--out", str(again)]) == 0
    for name in ("keypoints2d.json", "truth/cameras.json", "truth/hidden.json", "frames/000005.jpg",
                 "truth/masks/000005.png"):
        assert (again / name).read_bytes() == (run / name).read_bytes(), name
    other = tmp_path / "other"
    assert main(["render", *ARGS[:-1], "4", "--out", str(other), "--no-frames"]) == 0
    assert not (other / "frames").exists() and (other / "video.mp4").exists()
    assert (other / "keypoints2d.json").read_bytes() != (run / "keypoints2d.json").read_bytes()


def _camera(c, target):
    intr = Intrinsics.from_fov(640, 480, 60.0)
    from artraj.core.camera import CameraTrack

    cams = upright(CameraTrack(intr, look_at(np.asarray(c, float), np.asarray(target, float), np.array([0, 1.0, 0]))[None]))
    return cams.T_cam_world[0], intr


def _standing(x=0.0, z=0.0):
    """(15, 3) a person standing at (x, z), facing +z, arms hanging (world, Y-up, metres)."""
    p = {
        "pelvis": (0, 0.95, 0), "l_hip": (0.09, 0.95, 0), "r_hip": (-0.09, 0.95, 0), "neck": (0, 1.45, 0),
        "l_shoulder": (0.2, 1.43, 0), "r_shoulder": (-0.2, 1.43, 0), "head": (0, 1.62, 0.05),
        "l_elbow": (0.24, 1.15, 0), "r_elbow": (-0.24, 1.15, 0), "l_wrist": (0.26, 0.9, 0.05),
        "r_wrist": (-0.26, 0.9, 0.05), "l_knee": (0.1, 0.5, 0.02), "r_knee": (-0.1, 0.5, 0.02),
        "l_ankle": (0.1, 0.08, 0), "r_ankle": (-0.1, 0.08, 0),
    }
    return np.array([p[j] for j in JOINTS], float) + [x, 0, z]


def _draw(scene, X, T, intr):
    view = draw_scene(scene, T, intr.K, intr.width, intr.height)
    scene_only = view.image.copy()
    Xc = X @ T[:3, :3].T + T[:3, 3]
    body = draw_body(view.image, view, Xc, intr.K, np.array([0, -1.0, 0]))
    uv = Xc[:, :2] / Xc[:, 2:] @ intr.K[:2, :2].T + intr.K[:2, 2]
    return view, scene_only, body, hidden_joints(body, view, Xc, uv), uv


def test_a_box_hides_the_legs():
    """A 1.05 m box halfway between camera and person hides knees and ankles, not the hips or the head."""
    T, intr = _camera([0, 1.5, 4.0], [0, 1.0, 0])
    box = Box(np.array([0.0, 2.0]), np.array([1.0, 1.05, 0.3]), 0.0)
    scene = Scene((), (box,), (box_faces(np.random.default_rng(0), box),))
    X = _standing()
    view, scene_only, body, hidden, uv = _draw(scene, X, T, intr)
    h = dict(zip(JOINTS, hidden))
    assert all(h[j] == HIDDEN_BY_SCENE for j in ("l_knee", "r_knee", "l_ankle", "r_ankle"))
    assert all(h[j] == SEEN for j in ("pelvis", "l_hip", "r_hip", "neck", "head", "l_shoulder", "r_shoulder"))
    x0, y0, _, _ = body.box
    u, v = np.round(uv[JOINTS.index("l_ankle")]).astype(int)
    assert not body.visible[v - y0, u - x0]  # the mask stops at the box
    u, v = np.round(uv[JOINTS.index("head")]).astype(int)
    assert body.visible[v - y0, u - x0]


def test_the_body_hides_itself_and_the_mask_is_what_was_drawn():
    """A wrist behind the back is hidden, one in front of the chest is seen; the mask is the changed pixels."""
    T, intr = _camera([0, 1.2, 3.0], [0, 1.2, 0])
    scene = Scene((), (), ())
    X = _standing()
    X[JOINTS.index("l_wrist")] = [0.02, 1.1, -0.25]  # behind the spine, as seen from +z
    X[JOINTS.index("l_elbow")] = [0.2, 1.15, -0.2]
    X[JOINTS.index("r_wrist")] = [-0.02, 1.2, 0.3]  # in front of the chest
    X[JOINTS.index("r_elbow")] = [-0.22, 1.2, 0.15]
    view, scene_only, body, hidden, uv = _draw(scene, X, T, intr)
    h = dict(zip(JOINTS, hidden))
    assert h["l_wrist"] == HIDDEN_BY_BODY
    assert h["r_wrist"] == h["head"] == h["pelvis"] == SEEN
    mask = np.zeros(view.face_id.shape, bool)
    x0, y0, x1, y1 = body.box
    mask[y0:y1, x0:x1] = body.visible
    changed = np.any(view.image != scene_only, axis=-1)
    iou = (mask & changed).sum() / (mask | changed).sum()
    assert iou > 0.99
    # the silhouette has the size of the body: about 1.7 m x 0.45 m at 3 m
    f = intr.K[0, 0]
    assert 0.5 < mask.sum() / (1.62 * 0.45 * (f / 3.0) ** 2) < 1.3


@pytest.mark.parametrize("extra, message", [
    (["--size", "960by540"], "--size"),
    (["--size", "0x540"], "--size"),
    (["--hidden-drop", "1.5"], "--hidden-drop"),
    (["--frames", "5000"], "frames"),
    (["--start", "-3"], "--start"),
])
def test_bad_input_exits_2_and_writes_nothing(tmp_path, capsys, extra, message):
    out = tmp_path / "run"
    assert main(["render", str(WALK), "--frames", "4", "--size", "320x180", *extra, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_missing_mocap_and_unknown_camera(tmp_path, capsys):
    out = tmp_path / "run"
    assert main(["render", str(tmp_path / "nope.bvh"), "--out", str(out)]) == 2
    assert "nope.bvh" in capsys.readouterr().err
    with pytest.raises(SystemExit) as e:  # argparse's own check of the choices
        main(["render", str(WALK), "--camera", "drone", "--out", str(out)])
    assert e.value.code == 2
    assert "drone" in capsys.readouterr().err
    assert list(tmp_path.iterdir()) == []


def test_rerendering_replaces_only_its_own_files(tmp_path):
    out = tmp_path / "run"
    args = ["render", str(WALK), "--frames", "3", "--size", "320x180", "--out", str(out)]
    assert main(args + ["--seed", "1"]) == 0
    (out / "README.md").write_text("kept")
    (out / "frames" / "000099.jpg").write_bytes(b"stale")
    assert main(args + ["--seed", "2", "--no-frames"]) == 0
    assert (out / "README.md").read_text() == "kept"
    assert not (out / "frames").exists()  # replaced by this render's (none)
    assert read_keypoints2d(out / "keypoints2d.json").n_frames == 3
    assert [p.name for p in tmp_path.iterdir()] == ["run"]  # no temporary folder left
