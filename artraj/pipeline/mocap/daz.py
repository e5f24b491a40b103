"""The CMU "Daz-friendly" BVH (cgspeed): one Daz/Poser figure carrying every subject's motion.

These files (e.g. CMU 60_*, 61_*, 94_*, 135_*, some of 10, 12, 13, 14) name their joints
``hip, abdomen, chest, neck, head, leftEye, rightEye, lCollar, lShldr, lForeArm, lHand,
lButtock, lThigh, lShin, lFoot`` (and ``r*``). The artraj15 joints are lThigh (hip), lShin
(knee), lFoot (ankle), lShldr (shoulder), lForeArm (elbow), lHand (wrist); the figure has no
end site on its head, so :func:`prepare_daz` adds one, ``head_end`` (scheme ``daz``).

Every cgspeed Daz file carries the same figure (:data:`CGSPEED_FIGURE_CM`, about 1.6 m), not
the subject's own skeleton; the motion is the subject's rotations carried onto it. Measured
against the original ASF/AMC of the same clips (10_04, 13_11, 13_13, 13_32, 13_39, 13_40;
the Daz file has one added rest frame 0, see :func:`artraj.pipeline.mocap.looks_like_added_tpose`):

- The root translation is the subject's, in centimetres (pelvis within 1-4 cm of the AMC's
  in the ground plane).
- The subject's bone directions sit at a fixed direction in the Daz parent joint's frame,
  the same for every bone of a chain and for both subjects (spread about 1 degree):
  :data:`LEG_DIRECTION_L` for thigh and shank, :data:`ARM_DIRECTION_L` for upper arm and
  forearm (x mirrored on the right). The figure's own offsets point elsewhere (its forearm
  20 degrees forward, thigh and upper arm 4-7 degrees off), so read as they stand, the
  figure's wrists would be 20 degrees off the subject's. :func:`prepare_daz` re-aims those
  offsets (keeping the figure's lengths), which brings every limb direction to within about
  1 degree (median) of the AMC's.
- The CMU head end (the end of the ASF head bone, the ``head`` of the other schemes) sits
  :data:`HEAD_END_ABOVE_HEAD_CM` along the Daz head joint's up axis (21-26 cm over the six
  clips).

Files rescaled by their redistributors (the salsa clips 60_*, 61_* at 1/128) are recognised
by their offsets being proportional to the figure's, and read back in centimetres
(:func:`cgspeed_figure_scale`). A Daz-named figure of other proportions is mapped as it
stands: its joints, its head end at the same number of eye heights above the head joint, and
the unit chosen from its height like any other file.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .bvh import BVH

#: the cgspeed figure's offsets in centimetres: spine, eyes and the left side (the right side's
#: ``r*`` joints mirror x).
CGSPEED_FIGURE_CM: dict[str, tuple[float, float, float]] = {
    "abdomen": (0.0, 20.6881, -0.73152),
    "chest": (0.0, 11.7043, -0.48768),
    "neck": (0.0, 22.1894, -2.19456),
    "head": (-0.24384, 7.07133, 1.2192),
    "leftEye": (4.14528, 8.04674, 8.04672),
    "rightEye": (-3.6576, 8.04674, 8.04672),  # the eyes are not quite symmetric about the head joint
    "lCollar": (2.68224, 19.2634, -4.8768),
    "lShldr": (8.77824, -1.95073, 1.46304),
    "lForeArm": (28.1742, -1.7115, 0.48768),
    "lHand": (22.5879, 0.773209, 7.07136),
    "lButtock": (8.77824, 4.35084, 1.2192),
    "lThigh": (0.0, -1.70687, -2.19456),
    "lShin": (0.0, -36.8199, 0.73152),
    "lFoot": (-0.73152, -45.1104, -5.12064),
}

#: joints a Daz-named file must have for the scheme (and for :func:`prepare_daz`)
DAZ_JOINTS = ("hip", "head", "leftEye", "rightEye",
              *(s + n for s in "lr" for n in ("Shldr", "ForeArm", "Hand", "Thigh", "Shin", "Foot")))

#: the subject's thigh and shank in their Daz parent joint's frame (left; mean over the six
#: clips' frames, both sides, x mirrored); 4.7 degrees back from the joint's -y axis
LEG_DIRECTION_L = (-0.0098, -0.9967, -0.0811)
#: the subject's upper arm and forearm in their Daz parent joint's frame (left); 8.2 degrees
#: below the joint's +x axis
ARM_DIRECTION_L = (0.9897, -0.1428, 0.0)
#: the CMU head end above the Daz head joint, along the head's up axis (mean of the six clips)
HEAD_END_ABOVE_HEAD_CM = 24.5
#: the same in heights of the eyes above the head joint (8.05 cm on the cgspeed figure), for a
#: Daz-named figure of other proportions
HEAD_END_EYE_HEIGHTS = HEAD_END_ABOVE_HEAD_CM / CGSPEED_FIGURE_CM["leftEye"][1]

_REAIMED = {"Shin": LEG_DIRECTION_L, "Foot": LEG_DIRECTION_L, "ForeArm": ARM_DIRECTION_L,
            "Hand": ARM_DIRECTION_L}


def _figure_cm() -> dict[str, np.ndarray]:
    out = {}
    for name, off in CGSPEED_FIGURE_CM.items():
        out[name] = np.array(off)
        if name[0] == "l" and name[1].isupper():
            out["r" + name[1:]] = np.array(off) * (-1.0, 1.0, 1.0)
    return out


def looks_daz(names: tuple[str, ...] | list[str]) -> bool:
    """True when the skeleton has the Daz joints of :data:`DAZ_JOINTS`."""
    have = set(names)
    return all(j in have for j in DAZ_JOINTS)


def cgspeed_figure_scale(bvh: BVH, rtol: float = 0.01) -> float | None:
    """File units per centimetre when the file carries the cgspeed figure, else None.

    The figure is recognised by all of :data:`CGSPEED_FIGURE_CM`'s offsets (both sides) being
    one common multiple of the reference, within ``rtol`` of the figure's size.
    """
    ref = _figure_cm()
    if not all(n in bvh.names for n in ref):
        return None
    got = np.stack([bvh.offsets[bvh.index(n)] for n in ref])
    want = np.stack(list(ref.values()))
    scale = float(np.sum(got * want) / np.sum(want * want))
    if not scale > 0:
        return None
    size = np.linalg.norm(want, axis=1).max()
    if np.abs(got - scale * want).max() > rtol * scale * size:
        return None
    return scale


def prepare_daz(bvh: BVH) -> tuple[BVH, dict]:
    """A Daz-named BVH ready for scheme ``daz``: a ``head_end`` added, the limbs re-aimed.

    Returns the BVH (unchanged if not :func:`looks_daz`) and diagnostics: ``daz_figure``
    ("cgspeed" or "other"), ``daz_cm_per_unit`` (for the cgspeed figure, else None),
    ``daz_reaimed`` (the limb offsets of the cgspeed figure replaced as the module says).
    """
    if not looks_daz(bvh.names) or "head_end" in bvh.names:
        return bvh, {}
    scale = cgspeed_figure_scale(bvh)
    offsets = bvh.offsets.copy()
    if scale is not None:
        for side, mirror in (("l", 1.0), ("r", -1.0)):
            for name, direction in _REAIMED.items():
                i = bvh.index(side + name)
                d = np.array(direction) * (mirror, 1.0, 1.0)
                offsets[i] = np.linalg.norm(offsets[i]) * d / np.linalg.norm(d)
        above = HEAD_END_ABOVE_HEAD_CM * scale
    else:
        eyes = 0.5 * (bvh.offsets[bvh.index("leftEye")][1] + bvh.offsets[bvh.index("rightEye")][1])
        above = HEAD_END_EYE_HEIGHTS * eyes
    head = bvh.index("head")
    out = dataclasses.replace(
        bvh,
        names=bvh.names + ("head_end",),
        parents=bvh.parents + (head,),
        offsets=np.vstack([offsets, [0.0, above, 0.0]]),
        channels=bvh.channels + ((),),
        end_site=bvh.end_site + (True,),
    )
    diag = {"daz_figure": "cgspeed" if scale is not None else "other",
            "daz_cm_per_unit": None if scale is None else 1.0 / scale, "daz_reaimed": scale is not None}
    return out, diag
