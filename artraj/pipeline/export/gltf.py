"""glTF binary (GLB) writer: a skinned capsule body and one animation.

What the file holds (glTF 2.0: Y up, metres, right-handed, facing +Z):

- one node per joint, named after the artraj15 joint, nested as the joint
  tree; each node's rest translation is the joint's rest offset (the T-pose
  of :mod:`artraj.core.retarget`, with the pelvis at leg height above the
  origin), rest rotation identity;
- a skin over those nodes (inverse bind matrices of the rest pose) and a
  mesh bound to it: one capsule per bone and one per end site (hands, feet,
  top of the head), built with trimesh, each weighted fully to the joint
  whose rotation moves that bone;
- one animation ("motion"): a rotation per joint per frame, the pelvis'
  translation, and a translation for stretch joints; LINEAR samplers at the
  frame times ``i / fps``; quaternions kept in one hemisphere from frame to
  frame so that interpolation takes the short way.

trimesh builds the mesh but cannot write animations, so the file is
assembled with pygltflib.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pygltflib as G
import trimesh
from scipy.spatial.transform import Rotation

from artraj.core.retarget import Animation

from ..atomic import write_bytes_atomic

#: Capsule radius (m) of the bone ending at a joint, by joint name suffix.
BONE_RADIUS_M: dict[str, float] = {
    "hip": 0.07, "neck": 0.11, "shoulder": 0.06, "head": 0.05, "elbow": 0.045, "wrist": 0.035,
    "knee": 0.06, "ankle": 0.045,
}
#: Radius (m) of the end-site capsules (hand, foot, top of the head).
END_RADIUS_M: dict[str, float] = {"head": 0.09, "wrist": 0.04, "ankle": 0.045}


def _radius(table: dict[str, float], joint: str) -> float:
    return table[joint.split("_")[-1]]


def _capsule(a: np.ndarray, b: np.ndarray, radius: float) -> trimesh.Trimesh:
    """A capsule whose sphere centres are a and b (metres)."""
    d = b - a
    length = float(np.linalg.norm(d))
    mesh = trimesh.creation.capsule(height=max(length, 1e-6), radius=radius, count=[12, 8])
    T = trimesh.geometry.align_vectors([0.0, 0.0, 1.0], d / length) if length > 0 else np.eye(4)
    T[:3, 3] = 0.5 * (a + b)
    mesh.apply_transform(T)
    return mesh


@dataclass(frozen=True)
class BodyMesh:
    """The capsule body in the rest pose (metres, glTF axes).

    Attributes:
        vertices, normals: (V, 3).
        faces: (T, 3) vertex indices, counter-clockwise from outside.
        owner: (V,) the joint each vertex is bound to (weight 1).
        child: (V,) the joint at the far end of the vertex's bone capsule, or
            -1 for an end-site capsule (hand, foot, top of the head).
        radius: (V,) the capsule's radius: each vertex lies at this distance
            from the segment between its capsule's two sphere centres.
    """

    vertices: np.ndarray
    normals: np.ndarray
    faces: np.ndarray
    owner: np.ndarray
    child: np.ndarray
    radius: np.ndarray


def body_mesh(anim: Animation, root_rest_m: np.ndarray) -> BodyMesh:
    """One capsule per bone (bound to the bone's parent joint) and per end site (bound to the leaf)."""
    rest = anim.rest
    world = rest.world_positions + root_rest_m
    parts: list[tuple[trimesh.Trimesh, int, int, float]] = []
    for j, name in enumerate(rest.joints):
        p = rest.parents[j]
        if p >= 0:
            r = _radius(BONE_RADIUS_M, name)
            parts.append((_capsule(world[p], world[j], r), int(p), j, r))
        if j in rest.end_offsets:
            r = _radius(END_RADIUS_M, name)
            parts.append((_capsule(world[j], world[j] + rest.end_offsets[j], r), j, -1, r))
    verts, norms, faces, owner, child, radius = [], [], [], [], [], []
    base = 0
    for mesh, joint, far, r in parts:
        n = len(mesh.vertices)
        verts.append(mesh.vertices)
        norms.append(mesh.vertex_normals)
        faces.append(mesh.faces + base)
        owner.append(np.full(n, joint))
        child.append(np.full(n, far))
        radius.append(np.full(n, r))
        base += n
    return BodyMesh(*(np.concatenate(a) for a in (verts, norms, faces, owner, child, radius)))


def continuous_quaternions(R: np.ndarray) -> np.ndarray:
    """(F, J, 4) unit quaternions (x, y, z, w) of (F, J, 3, 3) rotations, sign-continuous over F."""
    f, J = R.shape[:2]
    q = Rotation.from_matrix(R.reshape(-1, 3, 3)).as_quat().reshape(f, J, 4)
    # q and -q are one rotation; choose each frame's sign by the previous one's.
    flip = np.sum(q[1:] * q[:-1], axis=-1) < 0
    sign = np.concatenate([np.ones((1, J)), np.cumprod(np.where(flip, -1.0, 1.0), axis=0)])
    return q * sign[..., None]


def root_rest_position(anim: Animation) -> np.ndarray:
    """(3,) the pelvis in the GLB's rest pose: up by the longer leg, so that the rest pose stands on y = 0."""
    rest = anim.rest
    legs = [sum(np.linalg.norm(rest.offsets[rest.joints.index(n)]) for n in (f"{s}_knee", f"{s}_ankle"))
            for s in "lr" if f"{s}_ankle" in rest.joints]
    return rest.axes[:, 1] * (max(legs) if legs else 1.0)


class _Blob:
    """The GLB binary chunk, with buffer views and accessors appended as data is added."""

    def __init__(self, gltf: G.GLTF2) -> None:
        self.gltf = gltf
        self.data = bytearray()

    def add(self, array: np.ndarray, gltf_type: str, component: int, target: int | None = None,
            minmax: bool = False) -> int:
        while len(self.data) % 4:
            self.data.append(0)
        raw = np.ascontiguousarray(array).tobytes()
        self.gltf.bufferViews.append(G.BufferView(buffer=0, byteOffset=len(self.data), byteLength=len(raw),
                                                  target=target))
        self.data.extend(raw)
        count = int(array.shape[0])
        acc = G.Accessor(bufferView=len(self.gltf.bufferViews) - 1, componentType=component, count=count,
                         type=gltf_type)
        if minmax:
            flat = array.reshape(count, -1)
            acc.min = [float(v) for v in flat.min(axis=0)]
            acc.max = [float(v) for v in flat.max(axis=0)]
        self.gltf.accessors.append(acc)
        return len(self.gltf.accessors) - 1


def glb_bytes(anim: Animation, fps: float) -> bytes:
    """The GLB file of an animation whose rest pose is Y-up, in metres."""
    rest = anim.rest
    J = len(rest.joints)
    if J > 255:
        raise ValueError(f"{J} joints, expected at most 255 (JOINTS_0 is stored as bytes)")
    root_rest = root_rest_position(anim)

    gltf = G.GLTF2(asset=G.Asset(version="2.0", generator="artraj export"))
    gltf.scene = 0
    blob = _Blob(gltf)
    children: dict[int, list[int]] = {}
    for j, p in enumerate(rest.parents):
        if p >= 0:
            children.setdefault(int(p), []).append(j)
    for j, name in enumerate(rest.joints):
        t = root_rest if j == 0 else rest.offsets[j]
        gltf.nodes.append(G.Node(name=name, translation=[float(v) for v in t], children=children.get(j, [])))

    world_rest = rest.world_positions + root_rest
    ibm = np.tile(np.eye(4, dtype=np.float32), (J, 1, 1))
    ibm[:, :3, 3] = -world_rest
    # glTF matrices are column-major: store each transposed.
    ibm_acc = blob.add(np.ascontiguousarray(np.transpose(ibm, (0, 2, 1))).reshape(J, 16).astype(np.float32),
                       G.MAT4, G.FLOAT)
    gltf.skins.append(G.Skin(name="artraj15", joints=list(range(J)), inverseBindMatrices=ibm_acc, skeleton=0))

    body = body_mesh(anim, root_rest)
    verts, norms, faces, owner = body.vertices, body.normals, body.faces, body.owner
    norms = norms / np.linalg.norm(norms, axis=1, keepdims=True)
    joints4 = np.zeros((len(verts), 4), dtype=np.uint8)
    joints4[:, 0] = owner
    weights4 = np.zeros((len(verts), 4), dtype=np.float32)
    weights4[:, 0] = 1.0
    index_type = G.UNSIGNED_SHORT if len(verts) < 65535 else G.UNSIGNED_INT
    index_dtype = np.uint16 if index_type == G.UNSIGNED_SHORT else np.uint32
    prim = G.Primitive(
        attributes=G.Attributes(
            POSITION=blob.add(verts.astype(np.float32), G.VEC3, G.FLOAT, G.ARRAY_BUFFER, minmax=True),
            NORMAL=blob.add(norms.astype(np.float32), G.VEC3, G.FLOAT, G.ARRAY_BUFFER),
            JOINTS_0=blob.add(joints4, G.VEC4, G.UNSIGNED_BYTE, G.ARRAY_BUFFER),
            WEIGHTS_0=blob.add(weights4, G.VEC4, G.FLOAT, G.ARRAY_BUFFER),
        ),
        indices=blob.add(faces.reshape(-1).astype(index_dtype), G.SCALAR, index_type, G.ELEMENT_ARRAY_BUFFER),
        material=0,
    )
    gltf.materials.append(G.Material(name="body", doubleSided=False,
                                     pbrMetallicRoughness=G.PbrMetallicRoughness(
                                         baseColorFactor=[0.8, 0.55, 0.4, 1.0], metallicFactor=0.0,
                                         roughnessFactor=0.8)))
    gltf.meshes.append(G.Mesh(name="body", primitives=[prim]))
    gltf.nodes.append(G.Node(name="body", mesh=0, skin=0))
    gltf.scenes.append(G.Scene(name="artraj", nodes=[0, len(gltf.nodes) - 1]))

    times = (np.arange(anim.n_frames) / fps).astype(np.float32)
    t_acc = blob.add(times, G.SCALAR, G.FLOAT, minmax=True)
    quats = continuous_quaternions(anim.local_rotations).astype(np.float32)
    quats /= np.linalg.norm(quats, axis=-1, keepdims=True)
    samplers, channels = [], []

    def channel(node: int, path: str, values: np.ndarray, gltf_type: str) -> None:
        samplers.append(G.AnimationSampler(input=t_acc, output=blob.add(values, gltf_type, G.FLOAT),
                                           interpolation="LINEAR"))
        channels.append(G.AnimationChannel(sampler=len(samplers) - 1,
                                           target=G.AnimationChannelTarget(node=node, path=path)))

    for j in range(J):
        if j == 0 or anim.stretch[j]:
            channel(j, "translation", np.ascontiguousarray(anim.translations[:, j]).astype(np.float32), G.VEC3)
        channel(j, "rotation", np.ascontiguousarray(quats[:, j]), G.VEC4)
    gltf.animations.append(G.Animation(name="motion", samplers=samplers, channels=channels))

    while len(blob.data) % 4:
        blob.data.append(0)
    gltf.buffers.append(G.Buffer(byteLength=len(blob.data)))
    gltf.set_binary_blob(bytes(blob.data))
    return b"".join(gltf.save_to_bytes())


def write_glb(path: str | Path, anim: Animation, fps: float) -> Path:
    """Write the animation as GLB, atomically; returns the path."""
    if not fps > 0:
        raise ValueError(f"{fps=} but expected frames per second > 0")
    if not np.allclose(anim.rest.axes[:, 1], [0.0, 1.0, 0.0]):
        raise ValueError("glTF is Y-up: expected a rest pose made with up='y'")
    return write_bytes_atomic(path, glb_bytes(anim, fps))
