"""Keypoint layouts of the formats artraj imports, and their mapping to artraj15, as data.

Each layout lists its keypoints in the order the format's own documentation
gives them (index i of a person's keypoint array is ``names[i]``):

- OpenPose BODY_25 and COCO-18: the keypoint ordering of OpenPose's
  ``doc/02_output.md`` ("Pose Output Format (BODY_25)", "(COCO)").
- COCO-17: ``categories[0].keypoints`` of the COCO 2017 person-keypoint
  annotations (cocodataset.org, "Keypoint Detection").
- MediaPipe Pose: the 33 ``PoseLandmark`` values of MediaPipe's pose solution
  and Pose Landmarker task.

``to_artraj15`` maps each artraj15 joint to a list of *alternatives*; each
alternative is a tuple of source keypoints, whose mean is the joint (one name:
copied; two names: their midpoint). The first alternative whose source
keypoints are all seen is used. Pelvis and neck are the midpoints of the hips
and shoulders, as ``docs/formats.md`` defines them, even where a format has its
own point (OpenPose's ``Neck`` and ``MidHip``, which approximate those
midpoints anyway): computing them keeps the torso one rigid
body of the hips and shoulders. The format's own point is the fallback when
one side is not seen. ``head`` is the nose.
"""

from __future__ import annotations

from dataclasses import dataclass

from artraj.core.skeleton import JOINTS


@dataclass(frozen=True)
class Layout:
    """A format's keypoints and how artraj15 is made from them."""

    name: str
    names: tuple[str, ...]
    to_artraj15: dict[str, tuple[tuple[str, ...], ...]]

    def __post_init__(self) -> None:
        if set(self.to_artraj15) != set(JOINTS):
            raise ValueError(f"layout {self.name}: mapping covers {sorted(self.to_artraj15)}, expected {JOINTS}")
        for joint, alternatives in self.to_artraj15.items():
            for alt in alternatives:
                unknown = [n for n in alt if n not in self.names]
                if unknown:
                    raise ValueError(f"layout {self.name}: {joint} uses unknown keypoints {unknown}")

    @property
    def size(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        return self.names.index(name)


def _mapping(nose: str, l: str, r: str, neck: str | None = None, pelvis: str | None = None,
             **parts: str) -> dict[str, tuple[tuple[str, ...], ...]]:
    """artraj15 from a format whose left/right keypoints are ``l + Part`` and ``r + Part``."""
    side = {"l": l, "r": r}

    def name(s: str, part: str) -> str:
        return side[s] + parts[part]

    m: dict[str, tuple[tuple[str, ...], ...]] = {}
    m["pelvis"] = ((name("l", "hip"), name("r", "hip")),) + (((pelvis,),) if pelvis else ())
    m["neck"] = ((name("l", "shoulder"), name("r", "shoulder")),) + (((neck,),) if neck else ())
    m["head"] = ((nose,),)
    for joint in JOINTS:
        if joint[:2] in ("l_", "r_"):
            m[joint] = ((name(joint[0], joint[2:]),),)
    return m


_OPENPOSE_PARTS = dict(hip="Hip", shoulder="Shoulder", elbow="Elbow", wrist="Wrist", knee="Knee", ankle="Ankle")
_SNAKE_PARTS = dict(hip="hip", shoulder="shoulder", elbow="elbow", wrist="wrist", knee="knee", ankle="ankle")

BODY_25 = Layout(
    "OpenPose BODY_25",
    ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist", "MidHip",
     "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar",
     "LBigToe", "LSmallToe", "LHeel", "RBigToe", "RSmallToe", "RHeel"),
    _mapping("Nose", "L", "R", neck="Neck", pelvis="MidHip", **_OPENPOSE_PARTS),
)

COCO_18 = Layout(
    "OpenPose COCO-18",
    ("Nose", "Neck", "RShoulder", "RElbow", "RWrist", "LShoulder", "LElbow", "LWrist",
     "RHip", "RKnee", "RAnkle", "LHip", "LKnee", "LAnkle", "REye", "LEye", "REar", "LEar"),
    _mapping("Nose", "L", "R", neck="Neck", **_OPENPOSE_PARTS),
)

COCO_17 = Layout(
    "COCO-17",
    ("nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
     "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip",
     "left_knee", "right_knee", "left_ankle", "right_ankle"),
    _mapping("nose", "left_", "right_", **_SNAKE_PARTS),
)

MEDIAPIPE_33 = Layout(
    "MediaPipe Pose 33",
    ("nose", "left_eye_inner", "left_eye", "left_eye_outer", "right_eye_inner", "right_eye",
     "right_eye_outer", "left_ear", "right_ear", "mouth_left", "mouth_right", "left_shoulder",
     "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_pinky",
     "right_pinky", "left_index", "right_index", "left_thumb", "right_thumb", "left_hip",
     "right_hip", "left_knee", "right_knee", "left_ankle", "right_ankle", "left_heel",
     "right_heel", "left_foot_index", "right_foot_index"),
    _mapping("nose", "left_", "right_", **_SNAKE_PARTS),
)

#: The CSV importer's layout: artraj15 itself, each joint copied; a pelvis or neck
#: left out is made from the hips or shoulders.
ARTRAJ15 = Layout(
    "artraj15", JOINTS,
    {**{j: ((j,),) for j in JOINTS}, "pelvis": (("pelvis",), ("l_hip", "r_hip")),
     "neck": (("neck",), ("l_shoulder", "r_shoulder"))},
)

#: OpenPose layouts by the number of keypoints per person.
OPENPOSE_BY_SIZE: dict[int, Layout] = {BODY_25.size: BODY_25, COCO_18.size: COCO_18}
