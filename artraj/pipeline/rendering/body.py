"""The person as shaded capsules, ray-cast per pixel with a depth buffer.

Each body part is a capsule (a segment between two joints with a radius; a
sphere when both ends are one joint). Within the part's bounding box in the
image, every pixel's ray ``X = z r``, ``r = K^-1 [u, v, 1]`` (so the ray
parameter is the camera depth z), is intersected with the capsule as the
union of a finite cylinder and two end spheres; the nearest hit over all
parts and the scene's own depth (:class:`~artraj.pipeline.rendering.scene.SceneView`)
decide what the pixel shows. The result is an exact depth order between
limbs, torso and scene objects, and the person mask of the visible body.
Shading: ambient, a key light from above and a headlight.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from artraj.core.skeleton import JOINTS, TORSO


@dataclass(frozen=True)
class Part:
    """A capsule between joints ``a`` and ``b`` (a sphere if a == b), radius metres, colour BGR."""

    name: str
    a: str
    b: str
    radius_m: float
    color_bgr: tuple[int, int, int]


_SHIRT, _SHIRT_L = (60, 70, 170), (80, 90, 190)
_SKIN = (120, 150, 200)
_PANTS, _PANTS_L = (110, 60, 35), (130, 80, 50)

#: The body: radii roughly those of an adult (upper arm 5 cm, thigh 7.5 cm, head 10 cm).
PARTS: tuple[Part, ...] = (
    Part("spine", "pelvis", "neck", 0.12, _SHIRT),
    Part("hips", "l_hip", "r_hip", 0.10, _PANTS),
    Part("chest", "l_shoulder", "r_shoulder", 0.07, _SHIRT),
    Part("l_flank", "l_hip", "l_shoulder", 0.08, _SHIRT_L),
    Part("r_flank", "r_hip", "r_shoulder", 0.08, _SHIRT),
    Part("neck", "neck", "head", 0.05, _SKIN),
    Part("head", "head", "head", 0.10, _SKIN),
    Part("l_upper_arm", "l_shoulder", "l_elbow", 0.05, _SHIRT_L),
    Part("r_upper_arm", "r_shoulder", "r_elbow", 0.05, _SHIRT),
    Part("l_forearm", "l_elbow", "l_wrist", 0.04, _SKIN),
    Part("r_forearm", "r_elbow", "r_wrist", 0.04, _SKIN),
    Part("l_thigh", "l_hip", "l_knee", 0.075, _PANTS_L),
    Part("r_thigh", "r_hip", "r_knee", 0.075, _PANTS),
    Part("l_shank", "l_knee", "l_ankle", 0.055, _PANTS_L),
    Part("r_shank", "r_knee", "r_ankle", 0.055, _PANTS),
)

_TORSO_PARTS = {"spine", "hips", "chest", "l_flank", "r_flank"}


def adjacent_parts(joint: str) -> frozenset[int]:
    """Indices of the parts a joint belongs to: a detector still sees a joint drawn on its own parts.

    Torso joints belong to the whole torso (its capsules overlap).
    """
    own = {i for i, p in enumerate(PARTS) if joint in (p.a, p.b)}
    if joint in TORSO:
        own |= {i for i, p in enumerate(PARTS) if p.name in _TORSO_PARTS}
    return frozenset(own)


ADJACENT: tuple[frozenset[int], ...] = tuple(adjacent_parts(j) for j in JOINTS)


@dataclass
class BodyView:
    """The drawn body in the image box ``[x0, x1) x [y0, y1)``.

    Attributes:
        box: (x0, y0, x1, y1) pixels.
        depth: (h, w) float32 camera depth of the nearest body surface, inf where none.
        part: (h, w) int16 part index there, -1 where none.
        visible: (h, w) bool, the body is in front of the scene there (the person mask).
    """

    box: tuple[int, int, int, int]
    depth: np.ndarray
    part: np.ndarray
    visible: np.ndarray


def _ray_capsule(rx, ry, a, b, r):
    """Depth z of the first hit of rays (rx, ry, 1) with the capsule a-b (camera frame); inf on a miss."""
    rr = rx * rx + ry * ry + 1.0
    z = np.full(rx.shape, np.inf, np.float32)
    for c in (a, b) if np.any(a != b) else (a,):
        # sphere |z r - c|^2 = r^2:  rr z^2 - 2 (r.c) z + |c|^2 - r^2 = 0
        rc = rx * c[0] + ry * c[1] + c[2]
        h = rc * rc - rr * (c @ c - r * r)
        hit = h >= 0
        t = (rc - np.sqrt(np.where(hit, h, 0))) / rr
        np.minimum(z, np.where(hit & (t > 0), t, np.inf), out=z)
    ba = b - a
    baba = ba @ ba
    if baba < 1e-12:
        return z
    # finite cylinder (Quilez's capsule test, ray origin at the camera centre)
    oa = -a
    bard = rx * ba[0] + ry * ba[1] + ba[2]
    rdoa = rx * oa[0] + ry * oa[1] + oa[2]
    baoa, oaoa = ba @ oa, oa @ oa
    A = baba * rr - bard * bard
    B = baba * rdoa - baoa * bard
    C = baba * oaoa - baoa * baoa - r * r * baba
    h = B * B - A * C
    ok = (h >= 0) & (A > 1e-12)
    t = (-B - np.sqrt(np.where(ok, h, 0))) / np.where(ok, A, 1)
    y = baoa + t * bard
    ok &= (y > 0) & (y < baba) & (t > 0)
    np.minimum(z, np.where(ok, t, np.inf), out=z)
    return z


def _part_box(a, b, r, K, width, height):
    """Pixel box (x0, y0, x1, y1) that holds a capsule's image, or None if it is off-image or too near."""
    zmin = min(a[2], b[2]) - r
    if zmin <= 0.05:
        return None
    pts = np.stack([a, b])
    uv = pts[:, :2] / pts[:, 2:3] * [K[0, 0], K[1, 1]] + K[:2, 2]
    pad = r * K[0, 0] / zmin + 2
    x0, y0 = np.floor(uv.min(0) - pad).astype(int)
    x1, y1 = np.ceil(uv.max(0) + pad).astype(int) + 1
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, width), min(y1, height)
    if x1 <= x0 or y1 <= y0:
        return None
    return x0, y0, x1, y1


def draw_body(image: np.ndarray, scene_view, joints_cam: np.ndarray, K: np.ndarray, light_cam: np.ndarray,
              ) -> BodyView | None:
    """Ray-cast the body into ``image`` (in place) where it is in front of the scene.

    Args:
        image: (H, W, 3) uint8 BGR frame with the scene already drawn.
        scene_view: the scene's :class:`~artraj.pipeline.rendering.scene.SceneView` of this frame.
        joints_cam: (15, 3) artraj15 joints in camera coordinates, metres.
        K: (3, 3) intrinsics (no skew).
        light_cam: (3,) unit direction towards the key light, camera frame.

    Returns:
        The :class:`BodyView`, or None if no part is in the image.
    """
    H, W = image.shape[:2]
    idx = {j: i for i, j in enumerate(JOINTS)}
    boxes = []
    for p in PARTS:
        a, b = joints_cam[idx[p.a]], joints_cam[idx[p.b]]
        boxes.append(_part_box(a, b, p.radius_m, K, W, H))
    present = [bx for bx in boxes if bx is not None]
    if not present:
        return None
    x0, y0 = min(bx[0] for bx in present), min(bx[1] for bx in present)
    x1, y1 = max(bx[2] for bx in present), max(bx[3] for bx in present)
    depth = np.full((y1 - y0, x1 - x0), np.inf, np.float32)
    part = np.full((y1 - y0, x1 - x0), -1, np.int16)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    ends_a = np.array([joints_cam[idx[p.a]] for p in PARTS], np.float32)
    ends_b = np.array([joints_cam[idx[p.b]] for p in PARTS], np.float32)
    radii = np.array([p.radius_m for p in PARTS], np.float32)
    for i, bx in enumerate(boxes):
        if bx is None:
            continue
        bx0, by0, bx1, by1 = bx
        rx = ((np.arange(bx0, bx1, dtype=np.float32) - cx) / fx)[None, :]
        ry = ((np.arange(by0, by1, dtype=np.float32) - cy) / fy)[:, None]
        rx, ry = np.broadcast_arrays(rx, ry)
        z = _ray_capsule(rx, ry, ends_a[i], ends_b[i], radii[i])
        sub = (slice(by0 - y0, by1 - y0), slice(bx0 - x0, bx1 - x0))
        win = z < depth[sub]
        depth[sub][win] = z[win]
        part[sub][win] = i
    # visibility against the scene and shading, once per covered pixel
    vv, uu = np.nonzero(part >= 0)
    zs = depth[vv, uu]
    front = zs < scene_view.depth_at(uu + x0, vv + y0)
    vv, uu, zs = vv[front], uu[front], zs[front]
    visible = np.zeros(depth.shape, bool)
    visible[vv, uu] = True
    pid = part[vv, uu]
    X = np.stack([zs * ((uu + x0 - cx) / fx), zs * ((vv + y0 - cy) / fy), zs], axis=-1).astype(np.float32)
    a, ba = ends_a[pid], ends_b[pid] - ends_a[pid]
    s = np.clip(np.sum((X - a) * ba, -1) / np.maximum(np.sum(ba * ba, -1), 1e-12), 0, 1)[:, None]
    n = (X - a - s * ba) / radii[pid, None]
    view_dir = -X / np.linalg.norm(X, axis=-1, keepdims=True)
    shade = 0.25 + 0.45 * np.clip(n @ light_cam.astype(np.float32), 0, None) + 0.35 * np.clip(np.sum(n * view_dir, -1), 0, None)
    colors = np.array([p.color_bgr for p in PARTS], np.float32)
    image[vv + y0, uu + x0] = np.clip(shade[:, None] * colors[pid], 0, 255).astype(np.uint8)
    return BodyView((x0, y0, x1, y1), depth, part, visible)


#: Why a joint is not seen (``truth/hidden.json``).
SEEN, HIDDEN_BY_BODY, HIDDEN_BY_SCENE = 0, 1, 2


def hidden_joints(body: BodyView | None, scene_view, joints_cam: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(15,) int8: per joint :data:`SEEN`, :data:`HIDDEN_BY_BODY` or :data:`HIDDEN_BY_SCENE`.

    A joint is hidden when, at the pixel of its true projection ``uv`` (15, 2)
    in this frame, the scene is nearer than the body and the joint, or the
    nearest body part is not one of the joint's own parts (:data:`ADJACENT`).
    Joints outside the image are not flagged here (the detector drops them
    anyway).
    """
    out = np.zeros(len(JOINTS), np.int8)
    if body is None:
        return out
    x0, y0, x1, y1 = body.box
    H, W = scene_view.face_id.shape
    for j in range(len(JOINTS)):
        if not np.all(np.isfinite(uv[j])):
            continue
        u, v = int(round(uv[j, 0])), int(round(uv[j, 1]))
        if not (0 <= u < W and 0 <= v < H):
            continue
        z_scene = float(scene_view.depth_at(np.array(u), np.array(v)))
        if x0 <= u < x1 and y0 <= v < y1:
            zb, pid = body.depth[v - y0, u - x0], body.part[v - y0, u - x0]
        else:
            zb, pid = np.inf, -1
        if z_scene < min(zb, joints_cam[j, 2]):
            out[j] = HIDDEN_BY_SCENE
        elif pid >= 0 and pid not in ADJACENT[j]:
            out[j] = HIDDEN_BY_BODY
    return out
