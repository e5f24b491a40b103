"""The static scene: a textured room (floor, walls, ceiling) with boxes in it.

Every surface is a planar textured quad (:class:`Face`). A frame is drawn
face by face with the plane's homography (``cv2.warpPerspective``) in
painter's order: room faces first (seen from inside a convex room they never
hide each other), then the boxes' front faces from the farthest box to the
nearest. Each face is clipped to the view frustum in camera coordinates
first, because a plane's homography also maps the points behind the camera.

Alongside the colour, the face index of every pixel is drawn into an id
buffer. On a plane ``n . X = d`` (camera frame) the inverse depth is affine
in the pixel, ``1/z = (n . K^-1 [u, v, 1]) / d``, so three coefficients per
face give the exact scene depth at any pixel (:meth:`SceneView.depth_at`),
which the body renderer and the occlusion test of the keypoints use.

World: Y-up, metres, floor y = 0 (as :mod:`artraj.core.synthetic`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import cv2
import numpy as np

from .textures import procedural_texture

UP = np.array([0.0, 1.0, 0.0])
NEAR_M = 0.05
_SUBPIXEL_BITS = 4


@dataclass(frozen=True)
class Face:
    """A textured parallelogram ``origin + a u + b v`` for a, b in [0, 1].

    Attributes:
        origin: (3,) world corner, metres.
        u, v: (3,) world edge vectors; texture x runs along u, y along v.
        texture: (H, W, 3) uint8 BGR, shading baked in.
        two_sided: drawn from both sides (else only where ``u x v`` faces the camera).
    """

    origin: np.ndarray
    u: np.ndarray
    v: np.ndarray
    texture: np.ndarray
    two_sided: bool = False

    @cached_property
    def normal(self) -> np.ndarray:
        n = np.cross(self.u, self.v)
        return n / np.linalg.norm(n)

    @cached_property
    def corners(self) -> np.ndarray:
        """(4, 3) world corners in order around the face."""
        o, u, v = self.origin, self.u, self.v
        return np.stack([o, o + u, o + u + v, o + v])


@dataclass(frozen=True)
class Box:
    """An upright box on the floor: centre (x, z), size (w, h, d) metres, yaw radians."""

    center_xz: np.ndarray
    size_m: np.ndarray
    yaw: float


@dataclass(frozen=True)
class Scene:
    """Room faces (drawn first, any order) and boxes (each a list of faces)."""

    room: tuple[Face, ...]
    boxes: tuple[Box, ...]
    box_faces: tuple[tuple[Face, ...], ...]
    background_bgr: tuple[int, int, int] = (90, 90, 90)


def _shade(texture: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """Bake a constant Lambert shade (light from above and one side) into a texture."""
    light = np.array([0.35, 0.85, 0.4])
    light /= np.linalg.norm(light)
    k = 0.55 + 0.45 * abs(float(normal @ light))
    return np.clip(texture.astype(np.float32) * k, 0, 255).astype(np.uint8)


def _textured_face(rng, origin, u, v, texels_per_m: float, *, max_texels: int = 2048, min_feature_px=3.0,
                   max_feature_m: float = 0.25):
    """A :class:`Face` with a fresh texture of about ``texels_per_m`` resolution, shapes up to ``max_feature_m``."""
    lu, lv = np.linalg.norm(u), np.linalg.norm(v)
    tpm = min(texels_per_m, max_texels / max(lu, lv))
    size = (max(8, int(round(lu * tpm))), max(8, int(round(lv * tpm))))
    tex = procedural_texture(rng, size, min_feature_px=min_feature_px, max_feature_px=max_feature_m * tpm)
    n = np.cross(u, v)
    return Face(np.asarray(origin, float), np.asarray(u, float), np.asarray(v, float),
                _shade(tex, n / np.linalg.norm(n)))


def box_faces(rng: np.random.Generator, box: Box, texels_per_m: float = 300.0) -> tuple[Face, ...]:
    """The five visible faces of a box (sides and top), normals pointing out."""
    w, h, d = box.size_m
    c, s = np.cos(box.yaw), np.sin(box.yaw)
    ex = np.array([c, 0.0, -s]) * w  # local x edge
    ez = np.array([s, 0.0, c]) * d  # local z edge
    ey = UP * h
    o = np.array([box.center_xz[0], 0.0, box.center_xz[1]]) - ex / 2 - ez / 2
    faces = [  # u x v points out of the box
        (o, ey, ex),  # -z side
        (o + ez, ex, ey),  # +z side
        (o, ez, ey),  # -x side
        (o + ex, ey, ez),  # +x side
        (o + ey, ez, ex),  # top
    ]
    out = [_textured_face(rng, origin, u, v, texels_per_m) for origin, u, v in faces]
    return tuple(out)


def _dist_to_segments(p: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(N,) distances (2D) from point p (2,) to the segments a-b, each (N, 2)."""
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-12), 0, 1)
    return np.linalg.norm(a + t[:, None] * ab - p, axis=1)


def _dist_to_polyline(p: np.ndarray, line: np.ndarray) -> float:
    """Distance (2D) from point p to the polyline (N, 2)."""
    if len(line) == 1:
        return float(np.linalg.norm(line[0] - p))
    return float(_dist_to_segments(p, line[:-1], line[1:]).min())


def _sight_lines_blocked(p: np.ndarray, radius: float, cams_xz: np.ndarray, subj_xz: np.ndarray) -> bool:
    """Whether a disc at p crosses a camera-to-subject line of sight (2D) in any frame."""
    return bool(_dist_to_segments(p, cams_xz, subj_xz).min() < radius)


def build_scene(
    rng: np.random.Generator,
    subject_xz: np.ndarray,
    camera_xz: np.ndarray,
    *,
    n_boxes: int = 14,
    margin_m: float = 3.0,
    wall_height_m: float = 3.2,
    max_occluders: int = 1,
    occluder: bool = False,
) -> Scene:
    """A room around the subject's path and the camera path, with boxes in it.

    The walls stand ``margin_m`` (plus a random 0-1.5 m) outside the bounding
    box of both paths, and the room is at least 9 m on a side, so the
    background is at realistic distances (3 to 10 m). Boxes keep 0.7 m from
    the subject's path and 1 m from the camera path; at most
    ``max_occluders`` of them (0.4-0.7 m tall) stand in a line of sight to
    the subject. With ``occluder``, if none landed there by chance, one low
    box (0.5-0.8 m) is put about 1 m in front of the subject in some frame's
    line of sight (:func:`_occluder`), so the scene hides the feet now and then.

    Args:
        subject_xz: (F, 2) ground track of the subject (pelvis x, z).
        camera_xz: (F, 2) camera centres (x, z).
    """
    pts = np.concatenate([subject_xz, camera_xz])
    lo, hi = pts.min(0) - margin_m - rng.uniform(0, 1.5, 2), pts.max(0) + margin_m + rng.uniform(0, 1.5, 2)
    grow = np.maximum(9.0 - (hi - lo), 0) / 2
    lo, hi = lo - grow, hi + grow
    (x0, z0), (x1, z1) = lo, hi
    H = wall_height_m
    floor = _textured_face(rng, [x0, 0, z0], [0, 0, z1 - z0], [x1 - x0, 0, 0], 120.0, min_feature_px=4.0)
    ceiling = _textured_face(rng, [x0, H, z0], [x1 - x0, 0, 0], [0, 0, z1 - z0], 60.0)
    walls = [  # normals point into the room
        _textured_face(rng, [x0, 0, z0], [x1 - x0, 0, 0], [0, H, 0], 150.0),
        _textured_face(rng, [x1, 0, z1], [x0 - x1, 0, 0], [0, H, 0], 150.0),
        _textured_face(rng, [x0, 0, z1], [0, 0, z0 - z1], [0, H, 0], 150.0),
        _textured_face(rng, [x1, 0, z0], [0, 0, z1 - z0], [0, H, 0], 150.0),
    ]
    boxes: list[Box] = []
    occluders = 0
    for _ in range(400):
        if len(boxes) >= n_boxes:
            break
        wd = rng.uniform(0.4, 1.3, 2)
        radius = 0.5 * float(np.hypot(*wd))
        p = rng.uniform(lo + radius + 0.2, hi - radius - 0.2)
        if _dist_to_polyline(p, subject_xz) < radius + 0.7 or _dist_to_polyline(p, camera_xz) < radius + 1.0:
            continue
        if any(np.linalg.norm(p - b.center_xz) < radius + 0.5 * np.hypot(b.size_m[0], b.size_m[2]) + 0.2
               for b in boxes):
            continue
        blocking = _sight_lines_blocked(p, radius, camera_xz, subject_xz)
        if blocking and occluders >= max_occluders:
            continue
        height = rng.uniform(0.4, 0.7) if blocking else rng.uniform(0.4, 2.0)
        occluders += blocking
        boxes.append(Box(p, np.array([wd[0], height, wd[1]]), float(rng.uniform(0, np.pi))))
    if occluder and occluders < max_occluders:
        box = _occluder(rng, subject_xz, camera_xz, boxes)
        if box is not None:
            boxes.append(box)
    faces = tuple(box_faces(rng, b) for b in boxes)
    return Scene((floor, ceiling, *walls), tuple(boxes), faces)


def _occluder(rng: np.random.Generator, subject_xz, camera_xz, boxes: list[Box], tries: int = 300,
              max_share: float = 0.3) -> Box | None:
    """A low box (0.5-0.8 m) about 1 m in front of the subject in some frame's line of sight, or None.

    It stands in the line of sight of at most ``max_share`` of the frames.

    From a camera at 1.5 m some 4 m away, such a box hides the feet and
    shanks for the frames whose line of sight crosses it, as furniture would.
    """
    F = len(subject_xz)
    for _ in range(tries):
        f = int(rng.integers(F))
        c, p_subj = camera_xz[f], subject_xz[f]
        d = np.linalg.norm(c - p_subj)
        wd = rng.uniform(0.4, 0.7, 2)
        radius = 0.5 * float(np.hypot(*wd))
        q = radius + 0.5 + rng.uniform(0, 0.4)  # distance from the subject along the line of sight
        if d < q + radius + 1.5:
            continue
        p = p_subj + (c - p_subj) * (q / d)
        # 1.5 m from the camera path, so it hides the feet rather than half the picture
        if _dist_to_polyline(p, subject_xz) < radius + 0.45 or _dist_to_polyline(p, camera_xz) < radius + 1.5:
            continue
        if any(np.linalg.norm(p - b.center_xz) < radius + 0.5 * np.hypot(b.size_m[0], b.size_m[2]) + 0.2
               for b in boxes):
            continue
        if np.mean(_dist_to_segments(p, camera_xz, subject_xz) < radius) > max_share:
            continue  # in the way for too much of the video (a still camera and a subject walking at it)
        return Box(p, np.array([wd[0], rng.uniform(0.5, 0.8), wd[1]]), float(rng.uniform(0, np.pi)))
    return None


# --- drawing ---------------------------------------------------------------


def _clip_polygon(poly: np.ndarray, planes: np.ndarray) -> np.ndarray:
    """Sutherland-Hodgman: keep the part of a convex (N, 3) polygon with n . X + d >= 0 for every plane (P, 4)."""
    for plane in planes:
        if len(poly) == 0:
            break
        s = poly @ plane[:3] + plane[3]
        out = []
        for i in range(len(poly)):
            j = (i + 1) % len(poly)
            if s[i] >= 0:
                out.append(poly[i])
            if (s[i] >= 0) != (s[j] >= 0):
                out.append(poly[i] + (poly[j] - poly[i]) * (s[i] / (s[i] - s[j])))
        poly = np.array(out).reshape(-1, 3)
    return poly


def frustum_planes(K: np.ndarray, width: int, height: int, margin_px: float = 2.0) -> np.ndarray:
    """(5, 4) planes n . X + d >= 0 (camera frame) bounding what the image sees, near plane first."""
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    left, right = (-margin_px - cx) / fx, (width - 1 + margin_px - cx) / fx
    top, bottom = (-margin_px - cy) / fy, (height - 1 + margin_px - cy) / fy
    return np.array([
        [0, 0, 1, -NEAR_M],
        [1, 0, -left, 0],  # x/z >= left
        [-1, 0, right, 0],  # x/z <= right
        [0, 1, -top, 0],
        [0, -1, bottom, 0],
    ], float)


@dataclass
class SceneView:
    """One drawn frame of the scene: colour, face ids and per-face inverse-depth planes.

    Attributes:
        image: (H, W, 3) uint8 BGR.
        face_id: (H, W) uint8, 0 for background, i + 1 for ``faces[i]``.
        invz_coef: (n_faces + 1, 3): ``1/z = a u + b v + c`` of each id (row 0 is zero: infinitely far).
    """

    image: np.ndarray
    face_id: np.ndarray
    invz_coef: np.ndarray

    def depth_at(self, u: np.ndarray, v: np.ndarray, ids: np.ndarray | None = None) -> np.ndarray:
        """Scene depth z (metres, camera frame) at integer pixels; inf where only background."""
        if ids is None:
            ids = self.face_id[v, u]
        a = self.invz_coef[ids]
        invz = a[..., 0] * u + a[..., 1] * v + a[..., 2]
        with np.errstate(divide="ignore"):
            return np.where(invz > 0, 1.0 / np.maximum(invz, 1e-12), np.inf)


def _draw_face(view: SceneView, face: Face, fid: int, R, t, K, Kinv, planes) -> None:
    H, W = view.face_id.shape
    poly_c = _clip_polygon(face.corners @ R.T + t, planes)
    if len(poly_c) < 3:
        return
    uv = poly_c[:, :2] / poly_c[:, 2:3] @ K[:2, :2].T + K[:2, 2]
    x0, y0 = np.maximum(np.floor(uv.min(0)).astype(int), 0)
    x1, y1 = np.minimum(np.ceil(uv.max(0)).astype(int) + 1, [W, H])
    if x1 <= x0 or y1 <= y0:
        return
    th, tw = face.texture.shape[:2]
    # texel (s, q) -> world origin + s/tw u + q/th v -> pixel, then into the bounding box
    Hm = K @ np.column_stack([R @ face.u / tw, R @ face.v / th, R @ face.origin + t])
    Hm = np.array([[1, 0, -x0], [0, 1, -y0], [0, 0, 1.0]]) @ Hm
    warped = cv2.warpPerspective(face.texture, Hm, (x1 - x0, y1 - y0), flags=cv2.INTER_LINEAR,
                                 borderMode=cv2.BORDER_REPLICATE)
    ids = view.face_id[y0:y1, x0:x1]
    pts = np.round((uv - [x0, y0]) * (1 << _SUBPIXEL_BITS)).astype(np.int32)
    cv2.fillConvexPoly(ids, pts, fid, cv2.LINE_8, _SUBPIXEL_BITS)
    mask = (ids == fid).view(np.uint8)
    cv2.copyTo(warped, mask, view.image[y0:y1, x0:x1])
    n_c = R @ face.normal
    d_c = float(n_c @ (R @ face.origin + t))
    view.invz_coef[fid] = (n_c @ Kinv) / d_c


def draw_scene(scene: Scene, T_cam_world: np.ndarray, K: np.ndarray, width: int, height: int) -> SceneView:
    """Draw the scene seen by one camera (painter's order, frustum-clipped faces)."""
    R, t = T_cam_world[:3, :3], T_cam_world[:3, 3]
    Kinv = np.linalg.inv(K)
    planes = frustum_planes(K, width, height)
    faces = all_faces(scene)
    view = SceneView(np.empty((height, width, 3), np.uint8), np.zeros((height, width), np.uint8),
                     np.zeros((len(faces) + 1, 3)))
    view.image[:] = scene.background_bgr
    center = -R.T @ t
    order = list(range(len(scene.room)))
    # boxes far to near; within a (convex) box the front faces never overlap
    dist = [np.linalg.norm(np.array([b.center_xz[0], b.size_m[1] / 2, b.center_xz[1]]) - center)
            for b in scene.boxes]
    first = len(scene.room)
    offsets = np.cumsum([first] + [len(f) for f in scene.box_faces])
    for bi in np.argsort(dist)[::-1]:
        order.extend(range(offsets[bi], offsets[bi] + len(scene.box_faces[bi])))
    for i in order:
        f = faces[i]
        if not f.two_sided and f.normal @ (center - f.origin) <= 0:
            continue  # back face
        _draw_face(view, f, i + 1, R, t, K, Kinv, planes)
    return view


def all_faces(scene: Scene) -> tuple[Face, ...]:
    """Room faces, then every box's faces, in id order (id = index + 1)."""
    return scene.room + tuple(f for fs in scene.box_faces for f in fs)
