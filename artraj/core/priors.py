"""Activity-independent anatomical priors on the branch choice.

The smoothness program alone cannot tell a limb from its mirror image about
the camera ray (both are smooth). Joint-angle limits can: each candidate of a
frame gets a cost ``weight * r^2 * violation^2`` (violation in radians beyond
a limit, r the bone length, so the cost is in m^2 like eq. 10). Costs are per
frame and per candidate, hence linear in the binary variables: the program
stays exact.

Angles are measured in the body frame built from the root part: x to the
subject's left (hips and shoulders), y up (pelvis to neck), z forward.
Limits follow common clinical ranges of motion (e.g. AAOS/Kendall tables):
hip extension about 30 degrees, knee and elbow hyperextension about 10,
shoulder extension about 60; margins are added so that normal motion pays
nothing.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from .candidates import Candidates


class PriorKind(StrEnum):
    NONE = "none"  # the paper's pure method
    ANATOMICAL = "anatomical"  # joint-angle limits (default)
    LEARNED = "learned"  # bone-direction densities learned from motion capture (artraj.core.pose_prior)


@dataclass(frozen=True, kw_only=True)
class PriorTuning:
    """The tuned numbers of the anatomical priors (how each was set: docs/tuning-log.md).

    Joint limits, degrees, beyond which a candidate pays ``weight * r^2 * violation^2``:
        hip_extension_deg, hip_adduction_deg, knee_hyperextension_deg, shoulder_extension_deg,
        elbow_hyperextension_deg, head_backward_deg: clinical ranges plus a margin.
        hip_rotation_deg: internal/external rotation of the thigh, which turns the knee's hinge axis.
        humeral_rotation_deg: the same for the upper arm and the elbow's hinge (the clinical range of
            internal rotation).
    Soft bands inside those limits, paying ``soft_weight`` times the limit's cost for the excess (a
    tie-breaker where the limits say nothing: the mirror image lies beyond them more often than not):
        humeral_rotation_soft_deg: the forearm's turn out of the unturned hinge plane.
        hip_adduction_soft_deg: the thigh's adduction.
    Where the limits fade out (a weight ``clip((x - start) / width, 0, 1)``):
        sagittal_fade_start, sagittal_fade_width: of an extension limit, x the bone's length out of
            the body's left axis (a bone raised sideways has no meaningful extension angle).
        hinge_fade_start, hinge_fade_width: of the elbow's hyperextension, x the upper arm's length out
            of the left axis (an arm held out sideways: its rotation, not the body, sets the hinge).
        shoulder_extension_max_up: the shoulder's limit applies only with the upper arm's up
            component below this (an arm raised high is not extended backwards).
    The torso as an elliptic cylinder between pelvis and neck that the arm does not enter:
        torso_width_fraction, torso_half_depth_m: for the elbows, half width a fraction of the narrower
            of the shoulder and (``torso_hip_scale`` times) the hip half widths, half depth in metres;
            inside the body, so a true elbow is never in it.
        core_width_fraction, core_half_depth_m: a slimmer core for the wrists (hands touch the belly).
    The learned prior:
        nll_cap: its cost is capped at this many nats above the bone's most likely direction (beyond
            it the table's floor speaks, not the data).
    """

    hip_extension_deg: float = 35.0
    hip_adduction_deg: float = 35.0
    knee_hyperextension_deg: float = 10.0
    shoulder_extension_deg: float = 65.0
    elbow_hyperextension_deg: float = 15.0
    head_backward_deg: float = 25.0
    hip_rotation_deg: float = 40.0
    humeral_rotation_deg: float = 70.0
    humeral_rotation_soft_deg: float = 40.0
    hip_adduction_soft_deg: float = 15.0
    soft_weight: float = 0.1
    sagittal_fade_start: float = 0.3
    sagittal_fade_width: float = 0.4
    hinge_fade_start: float = 0.4
    hinge_fade_width: float = 0.3
    shoulder_extension_max_up: float = 0.5
    torso_width_fraction: float = 0.75
    torso_half_depth_m: float = 0.11
    torso_hip_scale: float = 1.3
    core_width_fraction: float = 0.55
    core_half_depth_m: float = 0.07
    nll_cap: float = 12.0


#: the defaults, for callers that do not tune
DEFAULT_TUNING = PriorTuning()


def body_frames(root_world: dict[str, np.ndarray]) -> np.ndarray:
    """(F, 3, 3) rows x_left, y_up, z_forward of the torso in world axes.

    Args:
        root_world: torso joint name -> (F, 3) positions.
    """
    left = (root_world["l_hip"] - root_world["r_hip"]) + (root_world["l_shoulder"] - root_world["r_shoulder"])
    up = root_world["neck"] - root_world["pelvis"]
    x = left / np.linalg.norm(left, axis=1, keepdims=True)
    y = up - np.einsum("fi,fi->f", up, x)[:, None] * x
    y /= np.linalg.norm(y, axis=1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=1)


def _over(angle_rad: np.ndarray, limit_deg: float) -> np.ndarray:
    return np.clip(angle_rad - np.radians(limit_deg), 0.0, None)


def _sagittal(u: np.ndarray, t: PriorTuning) -> np.ndarray:
    """(F,) weight in [0, 1] of an extension angle: how far the bone lies out of the body's
    left axis. A bone raised sideways has a sagittal projection near zero and an arbitrary
    extension angle, so the limit fades out there."""
    return np.clip((np.hypot(u[:, 1], u[:, 2]) - t.sagittal_fade_start) / t.sagittal_fade_width, 0.0, 1.0)


def _out_of_hinge(upper: np.ndarray, lower: np.ndarray, axis_rotation_deg: float) -> np.ndarray:
    """(F,) radians by which a hinge's lower bone leaves its plane of flexion.

    The hinge axis is the body's left axis made perpendicular to the upper bone, turned about
    the upper bone by at most ``axis_rotation_deg`` (the ball joint above it rotates it). With
    flexion beta and axis rotation psi the lower bone's component along the unturned axis is
    ``sin(beta) sin(psi)``, so anything beyond ``|lower_perp| sin(psi_max)`` is a violation: a
    knee does not bend sideways.
    """
    x = np.array([1.0, 0.0, 0.0])
    n0 = x[None] - np.einsum("fi,i->f", upper, x)[:, None] * upper
    n0 /= np.maximum(np.linalg.norm(n0, axis=1, keepdims=True), 1e-9)
    side = np.abs(np.einsum("fi,fi->f", lower, n0))
    perp = np.linalg.norm(lower - np.einsum("fi,fi->f", lower, upper)[:, None] * upper, axis=1)
    allowed = perp * np.sin(np.radians(axis_rotation_deg))
    return np.clip(np.arcsin(np.clip(side, 0, 1)) - np.arcsin(np.clip(allowed, 0, 1)), 0.0, None)


def _hinge_defined(upper: np.ndarray, t: PriorTuning) -> np.ndarray:
    """(F,) weight in [0, 1]: how well the body's left axis defines a hinge axis for ``upper``.
    Zero with the bone within about 45 degrees of that axis (an arm held out sideways, where
    the humerus' rotation sets the axis and the forearm may point anywhere)."""
    w = np.sqrt(np.clip(1.0 - upper[:, 0] ** 2, 0.0, 1.0))
    return np.clip((w - t.hinge_fade_start) / t.hinge_fade_width, 0.0, 1.0)


def _behind_hinge(upper: np.ndarray, lower: np.ndarray) -> np.ndarray:
    """(F,) in [0, 1]: how far ``lower`` points against the hinge's direction of flexion.

    The unturned hinge axis is the body's left axis made perpendicular to ``upper``; flexion
    takes the lower bone towards ``upper x axis`` (forwards for a hanging arm, up for an arm
    raised forwards, behind the head for an arm raised overhead). With the axis turned by
    psi (|psi| < 90 degrees) and flexion beta, the lower bone's component against that
    direction is ``-sin(beta) cos(psi)``: positive only for hyperextension (beta < 0).
    """
    x = np.array([1.0, 0.0, 0.0])
    n0 = x[None] - upper[:, :1] * upper
    n0 /= np.maximum(np.linalg.norm(n0, axis=1, keepdims=True), 1e-9)
    front = np.cross(upper, n0)
    return np.clip(-np.einsum("fi,fi->f", lower, front), 0.0, 1.0)


def violation(joint: str, rel_body: np.ndarray, parent_bone_body: np.ndarray | None,
              tuning: PriorTuning = DEFAULT_TUNING) -> np.ndarray:
    """(F,) joint-limit violation in radians of the bone ``rel_body`` (F, 3), body axes.

    Args:
        joint: the child joint (the endpoint being placed).
        rel_body: unit vectors parent -> joint in body axes.
        parent_bone_body: unit vectors grandparent -> parent (for hinges), or None.
    """
    t = tuning
    u = rel_body
    side = 1.0 if joint.startswith("l_") else -1.0
    if joint.endswith("knee"):  # hip: a ball joint with limited extension and adduction
        ext = np.arctan2(-u[:, 2], -u[:, 1])
        add = np.arcsin(np.clip(-side * u[:, 0], -1, 1))
        return np.hypot(_over(ext, t.hip_extension_deg) * _sagittal(u, t), _over(add, t.hip_adduction_deg))
    if joint.endswith("ankle"):  # knee hinge about the body's left axis; flexion takes the shank backwards
        bend = np.einsum("fi,fi->f", np.cross(parent_bone_body, u), np.array([1.0, 0, 0])[None])
        hyper = _over(np.arcsin(np.clip(-bend, -1, 1)), t.knee_hyperextension_deg)
        return np.hypot(hyper, _out_of_hinge(parent_bone_body, u, t.hip_rotation_deg))
    if joint.endswith("elbow"):  # shoulder: limited extension (arm behind the body)
        ext = np.arctan2(-u[:, 2], -u[:, 1])
        return _over(ext, t.shoulder_extension_deg) * (u[:, 1] < t.shoulder_extension_max_up) * _sagittal(u, t)
    if joint.endswith("wrist"):  # elbow: flexion, in the hinge plane that the upper arm's rotation
        # allows, and hardly any hyperextension
        hyper = (_over(np.arcsin(_behind_hinge(parent_bone_body, u)), t.elbow_hyperextension_deg)
                 * _hinge_defined(parent_bone_body, t))
        return np.hypot(hyper, _out_of_hinge(parent_bone_body, u, t.humeral_rotation_deg))
    if joint == "head":  # the head point (nose) sits above and in front of the neck
        back = np.arctan2(-u[:, 2], u[:, 1])
        return _over(back, t.head_backward_deg)
    return np.zeros(len(u))


def preference(joint: str, rel_body: np.ndarray, parent_bone_body: np.ndarray | None,
               tuning: PriorTuning = DEFAULT_TUNING) -> np.ndarray:
    """(F,) radians beyond the soft band of a joint's range (zero for joints without one): the
    forearm's turn out of the unturned hinge plane beyond ``humeral_rotation_soft_deg``, the
    thigh's adduction beyond ``hip_adduction_soft_deg``."""
    if parent_bone_body is not None and joint.endswith("wrist"):
        return _out_of_hinge(parent_bone_body, rel_body, tuning.humeral_rotation_soft_deg)
    if joint.endswith("knee"):
        side = 1.0 if joint.startswith("l_") else -1.0
        return _over(np.arcsin(np.clip(-side * rel_body[:, 0], -1, 1)), tuning.hip_adduction_soft_deg)
    return np.zeros(len(rel_body))


def candidate_costs(
    joint: str,
    candidates_rel_world: tuple[np.ndarray, np.ndarray],
    body_world: np.ndarray,
    parent_bone_world: np.ndarray | None,
    radius_m: float,
    weight: float = 1.0,
    *,
    model=None,
    model_weight: float = 1.0,
    limits: bool = True,
    up_world: np.ndarray | None = None,
    tuning: PriorTuning = DEFAULT_TUNING,
) -> tuple[np.ndarray, np.ndarray]:
    """(F,) prior costs of the + and - candidates of every frame, in m^2: the joint limits'
    violation and, at ``tuning.soft_weight``, the soft band's excess (:func:`preference`); with a
    learned ``model``, ``model_weight * r^2`` times its -log density above the bone's most
    likely direction (capped at ``tuning.nll_cap``), and the limits only if ``limits``.

    Args:
        candidates_rel_world: (d_plus, d_minus), each (F, 3), relative to the parent.
        body_world: (F, 3, 3) from :func:`body_frames`.
        parent_bone_world: (F, 3) grandparent -> parent vectors, or None.
        model: an :class:`artraj.core.pose_prior.PosePrior`, or None.
        up_world: (3,) the world's up, for the model (None: unknown).
    """

    def to_body(v: np.ndarray) -> np.ndarray:
        b = np.einsum("fij,fj->fi", body_world, v)
        return b / np.linalg.norm(b, axis=1, keepdims=True)

    parent_b = None if parent_bone_world is None else to_body(parent_bone_world)
    up_b = None if up_world is None else np.einsum("fij,j->fi", body_world, np.asarray(up_world, dtype=float))
    out = []
    for d in candidates_rel_world:
        u = to_body(d)
        cost = np.zeros(len(u))
        if model is None or limits:
            v2 = (violation(joint, u, parent_b, tuning) ** 2
                  + tuning.soft_weight * preference(joint, u, parent_b, tuning) ** 2)
            cost += weight * radius_m**2 * v2
        if model is not None:
            excess = np.clip(model.nll(joint, u, parent_b, up_b) - model.nll_floor(joint), 0.0, tuning.nll_cap)
            cost += model_weight * radius_m**2 * excess
        out.append(np.nan_to_num(cost))
    return out[0], out[1]


def child_hinge_costs(
    child: str,
    candidates_rel_world: tuple[np.ndarray, np.ndarray],
    parent_world: np.ndarray,
    centers_world: np.ndarray,
    child_rays_world: np.ndarray,
    child_radius_m: float,
    body_world: np.ndarray,
    weight: float = 1.0,
    **model,
) -> list[tuple[np.ndarray, Candidates]]:
    """For each candidate of a knee (elbow): the hinge costs of its child's two candidates.

    A knee (or elbow) candidate is only as good as the hinge it leaves below it: the child's ray
    meets the sphere of the shank's (forearm's) length around the candidate in two points, each
    costed by :func:`candidate_costs` of the child with the candidate as its parent bone. The
    frame program pays the smaller of the two per frame (linear in the signs); the segment
    program keeps one child sign per stretch (:func:`child_segment_choice`).

    ``model`` (``model``, ``model_weight``, ``limits``, ``tuning``) is passed on to
    :func:`candidate_costs`. How far the child's ray misses the sphere is not a cost: a candidate
    nearer the camera always lies nearer the child's ray, so the miss measures depth, not truth.

    Returns, per candidate of ``candidates_rel_world``, ``(costs, child_candidates)``: ``costs``
    (2, F) for the child's + and - candidate around that knee (elbow) candidate,
    ``child_candidates`` the child's ray-sphere candidates there.
    """
    from .candidates import ray_sphere_candidates

    out = []
    for d in candidates_rel_world:
        cand = ray_sphere_candidates(centers_world, child_rays_world, parent_world + d, child_radius_m)
        costs = []
        for sgn in (1.0, -1.0):
            c = cand.points(np.full(len(d), sgn))
            cp, _ = candidate_costs(child, (c, c), body_world, d, child_radius_m, weight, **model)
            costs.append(np.nan_to_num(cp))
        out.append((np.stack(costs), cand))
    return out


#: two child costs closer than this (m^2, weighted) are a tie in :func:`child_segment_choice`
CHOICE_TIE_M2 = 1e-12


def child_segment_choice(
    costs: np.ndarray, child_segments: list[tuple[int, int]], frames: np.ndarray
) -> tuple[float, np.ndarray]:
    """Hinge cost of a stretch of knee (elbow) frames with one child sign per child segment, and
    those signs.

    Inside one of the child's own decisive segments (``child_segments``, the stretches between its
    grazes around this knee candidate) the child keeps one sign, so the stretch pays the better of
    its two signs summed there; other frames pay the better per frame (right more often than the
    per-frame minimum). ``frames`` (F,) bool marks the stretch.

    Returns ``(cost, child_sign)``: ``child_sign`` (F,) int8, the child's better sign (+1 for
    ``costs[0]``, -1 for ``costs[1]``) on ``frames``; 0 where the two cost the same (the hinge
    does not choose: a default there would be a preference of its own, see
    :func:`artraj.core.limbs._implied_costs`) and outside ``frames``.
    """

    def better(plus: np.ndarray | float, minus: np.ndarray | float) -> np.ndarray:
        tie = np.abs(np.subtract(plus, minus)) <= CHOICE_TIE_M2
        return np.where(tie, 0, np.where(np.less(plus, minus), 1, -1)).astype(np.int8)

    F = len(frames)
    sign = np.zeros(F, np.int8)
    used = np.zeros(F, bool)
    total = 0.0
    for a, b in child_segments:
        m = np.zeros(F, bool)
        m[a:b] = True
        m &= frames
        if m.any():
            plus, minus = float(costs[0][m].sum()), float(costs[1][m].sum())
            total += min(plus, minus)
            sign[m] = better(plus, minus)
            used |= m
    rest = frames & ~used
    sign[rest] = better(costs[0][rest], costs[1][rest])
    return total + float(np.minimum(costs[0], costs[1])[rest].sum()), sign


def torso_costs(
    candidates_world: tuple[np.ndarray, np.ndarray],
    root_world: dict[str, np.ndarray],
    body_world: np.ndarray,
    radius_m: float,
    weight: float = 1.0,
    *,
    core: bool = False,
    tuning: PriorTuning = DEFAULT_TUNING,
) -> tuple[np.ndarray, np.ndarray]:
    """(F,) costs of the + and - candidates (world points, (F, 3) each) for entering the torso
    (the slimmer core with ``core``, for the hands; sizes from ``tuning``).

    The violation is how deep the point lies inside the torso's elliptic cross-section
    (0 on its surface, 1 on its axis), costed ``weight * r^2 * v^2`` like the angle limits.
    """
    t = tuning
    width_fraction, half_depth_m = ((t.core_width_fraction, t.core_half_depth_m) if core
                                    else (t.torso_width_fraction, t.torso_half_depth_m))
    mid = 0.5 * (root_world["neck"] + root_world["pelvis"])
    half_len = 0.5 * np.linalg.norm(root_world["neck"] - root_world["pelvis"], axis=1)
    half_sh = 0.5 * np.linalg.norm(root_world["l_shoulder"] - root_world["r_shoulder"], axis=1)
    half_hip = 0.5 * np.linalg.norm(root_world["l_hip"] - root_world["r_hip"], axis=1)
    ax = width_fraction * np.minimum(half_sh, t.torso_hip_scale * half_hip)
    out = []
    for Y in candidates_world:
        b = np.einsum("fij,fj->fi", body_world, Y - mid)
        rr = np.sqrt((b[:, 0] / ax) ** 2 + (b[:, 2] / half_depth_m) ** 2)
        v = np.clip(1.0 - rr, 0.0, 1.0) * (np.abs(b[:, 1]) < half_len)
        out.append(np.nan_to_num(weight * radius_m**2 * v**2))
    return out[0], out[1]
