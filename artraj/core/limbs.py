"""Articulated trajectories, limb by limb from the root (Park & Sheikh 2011).

For each limb (parent -> child) in recursion order: ray-sphere candidates
(eq. 9), the branch program (eq. 10-12, exact, plus optional anatomical
priors), the spherical parameterisation (sec. 3.2) and, level by level, the
refinement by reprojection error (eq. 5-7). Limbs whose parent was itself
reconstructed use that reconstruction (eq. 6): head, elbows and knees first,
then wrists and ankles.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

import numpy as np

from .basis import dct_basis, outside_projector
from .branch import BranchSolution, build_quadratic, flip_descent, solve_branches, viterbi_incumbent
from .camera import CameraTrack
from .candidates import Candidates, MissPolicy, ray_sphere_candidates
from .pose_prior import PARTNER
from .priors import (
    PriorKind,
    PriorTuning,
    body_frames,
    candidate_costs,
    child_hinge_costs,
    child_segment_choice,
    torso_costs,
)
from .refine import LimbTerm, project_points, refine_level
from .segments import TAU_FRACTION, decisive_segments, solve_segments
from .skeleton import DEFAULT_HEIGHT_M, LIMB_JOINTS, PARENTS, TORSO, Skeleton
from .spherical import fit_angles, fit_spherical, from_angles, pole_rotation, to_angles
from .tracks import Keypoints2D, Motion, json_number


class Program(StrEnum):
    """Which discrete program picks the branches."""

    SEGMENTS = "segments"  # one sign per stretch between grazing frames, exact chain (default)
    FRAMES = "frames"  # one sign per frame, eq. 10-12 with the global basis (the paper's)


class PairMode(StrEnum):
    """Whether an upper arm's learned prior also depends on the other arm's choice (issue 19)."""

    OFF = "off"  # each limb alone
    SEQUENTIAL = "sequential"  # the second of a pair given the first's choice (the limb order)
    TWO_PASS = "two-pass"  # then each again given the other's latest choice


def default_program(prior: PriorKind) -> Program:
    """The branch program used when none is asked for: the paper's with ``--prior none``."""
    return Program.FRAMES if prior is PriorKind.NONE else Program.SEGMENTS


def default_options(prior: PriorKind = PriorKind.ANATOMICAL, **overrides) -> LimbOptions:
    """Options of ``artraj limbs`` for a prior (see :class:`LimbOptions` for what follows from it)."""
    return LimbOptions(prior=prior, **overrides)


@dataclass(frozen=True, kw_only=True)
class LimbTuning:
    """The limb stage's tuned numbers outside the priors (how each was set: docs/tuning-log.md).

    Attributes:
        cv_basis_sizes: how many basis sizes, spaced geometrically from ``k_min`` to the largest,
            the frame program's cross-validation tries.
        px_per_m: pixels per metre at the subject for a typical framing (focal ~1000 px at ~4 m);
            only scales the smoothness of the initial angle fit, which the refinement then corrects.
        length_from_rays_range: a bone length measured from the rays is kept within these factors
            of the anthropometric one.
        length_min_rays: with fewer observed rays than this, the anthropometric length.
    """

    cv_basis_sizes: int = 6
    px_per_m: float = 250.0
    length_from_rays_range: tuple[float, float] = (0.8, 1.25)
    length_min_rays: int = 10


@dataclass(frozen=True, kw_only=True)
class LimbOptions:
    """Options of the limb stage (how the defaults were chosen: docs/tuning-log.md).

    Attributes:
        prior: "anatomical" (default) or "none" (the paper's pure method).
        prior_weight: scale of the anatomical costs against the segment program's crossing
            terms (m^2 both); the crossings pick the right sign pair only about 70% of the time,
            the priors nearly always, so the priors weigh more.
        k: basis size for every limb; None chooses it per limb by cross-validation.
        k_min, k_max_fraction: range searched by cross-validation (K <= F * fraction) with the
            frame program; with the segment program, F * k_max_fraction is the program's basis.
        cv_folds: held-out folds for the cross-validation.
        free_k_fractions: with the segment program, the unpenalised basis sizes of the refinement
            (fractions of F) among which cross-validation picks one per limb.
        miss_policy: how a ray that misses the sphere is handled.
        refine: run the reprojection refinement.
        f_scale_px: robust loss scale (Huber) in pixels.
        max_nodes: the frame program's node cap (fast mode beyond it): more nodes certify more
            limbs, at more CPU time.
        program: "segments" or "frames" (default: frames with prior none, else segments).
        refine_k_fraction: refinement basis K = F * fraction when larger than the program's
            (default 0 with prior none, else 0.25).
        accel_weight_px: smoothness of the coefficients beyond the program's basis, pixels per
            metre per frame^2 (default 0 with prior none, else 100).
        parent_choice_weight: with the segment program, a wrist (ankle) candidate farther than its
            mirror image from the wrist its elbow's (knee's) program chose pays this times r^2
            (see :func:`_implied_costs`; 0 = off).
        length_percentile: a bone length not given is measured from the rays (this percentile
            of the parent's distance to them, within ``tuning.length_from_rays_range`` of the
            anthropometric length; see ``_length_from_rays``) before the branch choice; 0 = the
            anthropometric length (default 0 with prior none, the paper's method, else 75).
        pose_prior: with ``prior="learned"``, the :class:`artraj.core.pose_prior.PosePrior`.
        learned_weight: scale of the learned prior's cost (m^2 per nat per m^2 of bone length).
        learned_limits: with the learned prior, also the hand-set joint limits.
        pair_prior: with the learned prior, whether an upper arm's cost also depends on the other
            one's chosen direction (:meth:`artraj.core.pose_prior.PosePrior.nll_pair`), for the bones
            whose pair table the prior holds (the shipped one: the upper arms; a file built before
            the tables: none, each limb alone). Default two passes (docs/prior.md).
        pair_weight: scale of that cost against the bone's own learned cost.
        depth_weight: where the keypoints carry the detector's depths (``Keypoints2D.depth_px``,
            MediaPipe's ``z``), how much the candidate nearer the depth they imply is preferred
            (:func:`depth_hint_costs`; nats of the learned prior's scale, 0 = off). Without
            depths it does nothing.
        depth_scale: the detector's depth over the true relative depth (MediaPipe's ``z`` is
            about three times too deep: docs/prior.md).
        depth_sigma: the hint's error, as a fraction of the bone's length.
        prior_tuning: the anatomical priors' limits, bands and sizes (:class:`artraj.core.priors.PriorTuning`).
        tuning: the stage's other tuned numbers (:class:`LimbTuning`).
    """

    prior: PriorKind = PriorKind.ANATOMICAL
    program: Program | None = None
    prior_weight: float = 100.0
    k: int | None = None
    k_min: int = 3
    k_max_fraction: float = 0.1
    cv_folds: int = 5
    free_k_fractions: tuple[float, ...] = (0.1, 0.15, 0.2, 0.25)
    miss_policy: MissPolicy = MissPolicy.TANGENT
    refine: bool = True
    f_scale_px: float = 3.0
    max_nodes: int = 1 << 14
    refine_k_fraction: float | None = None
    accel_weight_px: float | None = None
    parent_choice_weight: float = 0.1
    length_percentile: float | None = None
    pose_prior: object | None = None
    learned_weight: float = 0.03
    learned_limits: bool = False
    pair_prior: PairMode = PairMode.TWO_PASS
    pair_weight: float = 1.0
    depth_weight: float = 0.0
    depth_scale: float = 0.3
    depth_sigma: float = 0.5
    prior_tuning: PriorTuning = field(default_factory=PriorTuning)
    tuning: LimbTuning = field(default_factory=LimbTuning)

    def __post_init__(self) -> None:
        # Left as None, these follow the prior: with "none" the paper's pure method (frame-wise
        # program, refinement in the program's own basis, no smoothness term); otherwise the
        # segment program and the larger refinement basis whose extra coefficients are penalised.
        object.__setattr__(self, "prior", PriorKind(self.prior))  # "none" as well as PriorKind.NONE
        paper = self.prior is PriorKind.NONE
        if self.program is None:
            object.__setattr__(self, "program", Program.FRAMES if paper else Program.SEGMENTS)
        object.__setattr__(self, "program", Program(self.program))  # "frames" as well as Program.FRAMES
        object.__setattr__(self, "pair_prior", PairMode(self.pair_prior))
        if self.refine_k_fraction is None:
            object.__setattr__(self, "refine_k_fraction", 0.0 if paper else 0.25)
        if self.accel_weight_px is None:
            object.__setattr__(self, "accel_weight_px", 0.0 if paper else 100.0)
        if self.length_percentile is None:
            object.__setattr__(self, "length_percentile", 0.0 if paper else 75.0)
        if self.parent_choice_weight < 0:
            raise ValueError(f"parent_choice_weight={self.parent_choice_weight} but expected >= 0 (0 = off)")
        if self.prior is PriorKind.LEARNED and self.pose_prior is None:
            raise ValueError("prior='learned' needs a pose_prior (artraj.core.pose_prior.PosePrior)")
        if not self.depth_weight >= 0:
            raise ValueError(f"depth_weight={self.depth_weight} but expected >= 0 (0 = off)")
        if not (self.depth_scale > 0 and self.depth_sigma > 0):
            raise ValueError(f"depth_scale={self.depth_scale}, depth_sigma={self.depth_sigma}: expected both > 0")
        if not 0.0 <= self.length_percentile <= 100.0:
            raise ValueError(f"length_percentile={self.length_percentile} but expected 0 to 100 (0 = off)")


@dataclass
class LimbResult:
    """Per-limb outcome; ``diagnostics()`` is what motion.json records."""

    joint: str
    parent: str
    k: int
    radius_m: float
    radius_refined: bool
    positions_world: np.ndarray
    branches: BranchSolution
    n_observed: int
    n_missed_rays: int
    miss_policy: str
    prior: str
    cv_errors_px: dict[int, float] = field(default_factory=dict)
    reprojection_rms_px: float = float("nan")
    reconstructibility: float = float("nan")
    k_refine: int = 0

    def diagnostics(self) -> dict:
        b = self.branches
        signs = b.sign[b.sign != 0]
        return {
            "parent": self.parent,
            "basis_size": self.k,
            "refine_basis_size": self.k_refine or self.k,
            "length_m": round(self.radius_m, 6),
            "length_refined": self.radius_refined,
            "reconstructibility": json_number(self.reconstructibility, sig=6),
            "program_value": json_number(b.value, sig=6),
            "program_lower_bound": json_number(b.lower_bound, sig=6),
            "optimality_gap": json_number(b.gap, sig=6),
            "relative_gap": json_number(b.gap / max(abs(b.value), 1e-300), sig=6),
            "certified": bool(b.certified()),
            "fast_mode_capped": b.capped,
            "program_nodes": b.nodes,
            "program_seconds": round(b.seconds, 4),
            "branch_switches": int(np.sum(signs[1:] != signs[:-1])),
            "observed_frames": self.n_observed,
            "missed_rays": self.n_missed_rays,
            "miss_policy": self.miss_policy,
            "prior": self.prior,
            "cv_reprojection_px": {str(k): json_number(v, sig=6) for k, v in self.cv_errors_px.items()},
            "reprojection_rms_px": json_number(self.reprojection_rms_px, sig=6),
        }


def reconstructibility(
    centers_world: np.ndarray, parent_world: np.ndarray, child_world: np.ndarray, theta: np.ndarray, observed: np.ndarray
) -> float:
    """eta_a (eq. 13, as we read it): camera motion relative to the parent outside the basis,
    over the limb's relative motion outside the basis.

    ``eta_a = |P_perp (C - P)| / |P_perp (X - P)|`` over the observed frames; large
    values mean the camera's motion relative to the parent is not explained by
    the basis, so the limb can be separated from it.
    """
    P = outside_projector(theta, observed)
    num = np.linalg.norm(P @ (centers_world - parent_world)[observed])
    den = np.linalg.norm(P @ (child_world - parent_world)[observed])
    return float(num / max(den, 1e-12))


#: limbs whose choice also pays for the hinge their child's ray leaves below them (see
#: :func:`artraj.core.priors.child_hinge_costs`)
CHILD = {"l_knee": "l_ankle", "r_knee": "r_ankle", "l_elbow": "l_wrist", "r_elbow": "r_wrist"}


def _priors(
    joint: str, cand: Candidates, body: np.ndarray | None, grand_bone: np.ndarray | None, radius: float,
    opts: LimbOptions, child: tuple[np.ndarray, np.ndarray, np.ndarray, float] | None = None,
    root: dict[str, np.ndarray] | None = None, parent_world: np.ndarray | None = None,
    up_world: np.ndarray | None = None,
) -> tuple[np.ndarray | None, np.ndarray | None]:
    """Prior costs of both candidates; ``child`` = (parent, centres, child rays, child length);
    ``root`` = the torso joints and ``parent_world`` (F, 3) the parent, for the arms' torso term."""
    if opts.prior is PriorKind.NONE or body is None:
        return None, None
    dp = cand.points(np.ones(cand.n_frames))
    dm = cand.points(-np.ones(cand.n_frames))
    pp, pm = candidate_costs(joint, (dp, dm), body, grand_bone, radius, opts.prior_weight, **_model(opts, up_world))
    if child is not None and opts.program is not Program.SEGMENTS:
        parent, centers, rays, r_child = child
        pair = child_hinge_costs(CHILD[joint], (dp, dm), parent, centers, rays, r_child, body, opts.prior_weight,
                                 **_model(opts, up_world))
        cp, cm = (np.minimum(costs[0], costs[1]) for costs, _ in pair)
        pp, pm = pp + cp, pm + cm
    if root is not None and parent_world is not None and joint.endswith(("elbow", "wrist")):
        # the arm does not pass through the torso (the hand through a slimmer core)
        tp, tm = torso_costs((parent_world + dp, parent_world + dm), root, body, radius, opts.prior_weight,
                             core=joint.endswith("wrist"), tuning=opts.prior_tuning)
        pp, pm = pp + tp, pm + tm
    pp[~cand.observed] = 0
    pm[~cand.observed] = 0
    return pp, pm


def _model(opts: LimbOptions, up_world: np.ndarray | None = None) -> dict:
    """The tuning and the learned prior's arguments of :func:`artraj.core.priors.candidate_costs`."""
    if opts.prior is not PriorKind.LEARNED:
        return {"tuning": opts.prior_tuning}
    return {"model": opts.pose_prior, "model_weight": opts.learned_weight, "limits": opts.learned_limits,
            "up_world": up_world, "tuning": opts.prior_tuning}


class _ChildHinge:
    """The segment program's child term for a knee (elbow), and where its choice puts the child.

    ``cost(frames, sign)`` (m^2) is the child's hinge below each knee candidate with one child
    sign per stretch between the child's grazes (:func:`artraj.core.priors.child_segment_choice`);
    :meth:`implied_child` is the ankle (wrist) point that the knee's chosen signs and those child
    signs give, per frame.
    """

    def __init__(self, joint: str, cand: Candidates, child: tuple, body: np.ndarray, opts: LimbOptions,
                 up_world: np.ndarray | None = None, child_hint: tuple[CameraTrack, np.ndarray] | None = None) -> None:
        parent, centers, rays, r_child = child
        F = cand.n_frames
        self.parent, self.cand = parent, cand
        self.rel = {1: cand.points(np.ones(F)), -1: cand.points(-np.ones(F))}
        pair = child_hinge_costs(CHILD[joint], (self.rel[1], self.rel[-1]), parent, centers, rays, r_child, body,
                                 opts.prior_weight, **_model(opts, up_world))
        self.by_sign = {}
        for s, (costs, child_cand) in zip((1, -1), pair):
            if child_hint is not None:  # the child's detected depth, as its own program weighs it
                hp, hm = depth_hint_costs(child_cand, child_hint[0], parent + self.rel[s], child_hint[1], r_child, opts)
                costs = costs + np.stack([hp, hm])
            costs = np.where(cand.observed, costs, 0.0)
            self.by_sign[s] = (costs, decisive_segments(child_cand, TAU_FRACTION * r_child), child_cand)

    def cost(self, frames: np.ndarray, s: int) -> float:
        costs, segs, _ = self.by_sign[s]
        return child_segment_choice(costs, segs, frames)[0]

    def implied_child(self, segments: list[tuple[int, int]], segment_sign: np.ndarray) -> np.ndarray:
        """(F, 3) world points of the child that the chosen knee (elbow) segments imply; NaN on
        frames outside them and where the child's two candidates cost the same."""
        F = self.cand.n_frames
        out = np.full((F, 3), np.nan)
        for (a, b), s in zip(segments, segment_sign.tolist()):
            frames = np.zeros(F, bool)
            frames[a:b] = self.cand.observed[a:b]
            costs, segs, child_cand = self.by_sign[s]
            _, child_sign = child_segment_choice(costs, segs, frames)
            chosen = frames & (child_sign != 0)  # where the hinge chose a side
            out[chosen] = (self.parent + self.rel[s] + child_cand.points(child_sign.astype(float)))[chosen]
        return out


#: a depth hint's cost is capped (nats): a detector's depth that is far off costs a bounded amount
DEPTH_CAP_NATS = 4.0
#: the joints whose detected depth is used. MediaPipe's z orders a knee, an ankle or the head in front
#: of or behind its parent as the multi-view reference does in 67-100% of frames (mean 92%), an
#: elbow or a wrist in 13-100% (mean 75%; whole views below 50%): on the arms it misleads
#: (docs/prior.md, "Depth hints")
DEPTH_HINT_JOINTS = ("l_knee", "r_knee", "l_ankle", "r_ankle", "head")


def _depth_hint_px(keypoints: Keypoints2D, joint: str, parent: str, opts: LimbOptions) -> np.ndarray | None:
    """(F,) ``joint``'s detected depth less ``parent``'s (pixels), or None where the hints are off, the
    keypoints carry no depths or the joint does not read them (:data:`DEPTH_HINT_JOINTS`)."""
    if opts.depth_weight <= 0 or keypoints.depth_px is None or joint not in DEPTH_HINT_JOINTS:
        return None
    depth = keypoints.depth_px
    return depth[:, keypoints.joints.index(joint)] - depth[:, keypoints.joints.index(parent)]


def depth_hint_costs(cand: Candidates, cams: CameraTrack, parent_world: np.ndarray, hint_px: np.ndarray,
                     radius: float, opts: LimbOptions) -> tuple[np.ndarray, np.ndarray]:
    """(F,) costs of the + and - candidates from the detector's relative depth of the bone.

    ``hint_px`` (F,) is the child's detected depth minus its parent's (pixels, smaller = nearer).
    At the parent's distance Z it is ``hint_px * Z / f`` metres along the optical axis, times
    ``1 / depth_scale`` (the detector's depths are too deep); each candidate pays
    ``min(cap, (d - hint)^2 / (2 (depth_sigma r)^2))`` nats for its own depth ``d`` relative to
    the parent, scaled like the learned prior (``depth_weight * learned_weight * r^2``). A cost
    per frame and candidate, so the branch program stays exact. Zero where either depth is
    missing or the joint is unseen.
    """
    R = cams.T_cam_world[:, :3, :3]
    t = cams.T_cam_world[:, :3, 3]
    axis = R[:, 2]  # (F, 3) the optical axis in the world
    z_parent = np.einsum("fi,fi->f", axis, parent_world) + t[:, 2]
    hint_m = hint_px * z_parent / cams.K()[:, 0, 0] * opts.depth_scale
    sigma = opts.depth_sigma * radius
    scale = opts.depth_weight * opts.learned_weight * radius ** 2
    out = []
    for sign in (1.0, -1.0):
        d = np.einsum("fi,fi->f", axis, cand.points(np.full(cand.n_frames, sign)))
        nats = np.minimum(DEPTH_CAP_NATS, 0.5 * ((d - hint_m) / sigma) ** 2)
        out.append(np.where(cand.observed & np.isfinite(nats), scale * nats, 0.0))
    return out[0], out[1]


def _pair_costs(joint: str, cand: Candidates, body: np.ndarray, partner_rel: np.ndarray, radius: float,
                opts: LimbOptions) -> tuple[np.ndarray, np.ndarray]:
    """(F,) costs of the + and - candidates of an upper arm given its partner's chosen
    direction ``partner_rel`` (F, 3, world; NaN where unknown): ``pair_weight * learned_weight * r^2``
    times ``-log p(v | partner) + log p(v)`` (capped at the learned cap either way), less the smaller
    of the two per frame, so a frame pays only for the candidate its partner makes less likely."""
    prior, t = opts.pose_prior, opts.prior_tuning
    F = cand.n_frames

    def to_body(v: np.ndarray) -> np.ndarray:
        return np.einsum("fij,fj->fi", body, v)

    w = to_body(partner_rel)
    c = [np.clip(prior.nll_pair(joint, to_body(cand.points(np.full(F, s))), w), -t.nll_cap, t.nll_cap)
         for s in (1.0, -1.0)]
    low = np.minimum(c[0], c[1])
    scale = opts.pair_weight * opts.learned_weight * radius**2
    ok = cand.observed & np.isfinite(low)
    return tuple(np.where(ok, scale * (x - low), 0.0) for x in c)


def _implied_costs(cand: Candidates, parent_world: np.ndarray, implied_world: np.ndarray, radius: float,
                   weight: float) -> tuple[np.ndarray, np.ndarray]:
    """(F,) costs of the + and - candidates of a wrist (ankle): ``weight * r^2`` for the one farther
    from the point its elbow's (knee's) segment program chose with the elbow (:class:`_ChildHinge`).

    The elbow's program weighs the wrist's hinge below each elbow candidate, with one wrist sign per
    stretch of the wrist's own segments, so it has chosen a wrist as well as an elbow; the wrist's
    own program, around the refined elbow a few centimetres away, sees a hinge that tells its two
    candidates apart less well. The cost is a small one (at the default weights, the size of a 1.8
    degree joint-limit violation), so the child's own limits still rule where they speak.

    Where the child's two candidates cost the parent's program the same, it has not chosen, and
    nothing is implied (:func:`artraj.core.priors.child_segment_choice`): a default there (the farther,
    i.e. lower, candidate) would be a posture prior, not an anatomical one.
    """
    F = cand.n_frames
    ok = cand.observed & np.all(np.isfinite(implied_world), axis=1)
    target = implied_world - parent_world
    dp = np.linalg.norm(cand.points(np.ones(F)) - target, axis=1)
    dm = np.linalg.norm(cand.points(-np.ones(F)) - target, axis=1)
    c = weight * radius**2
    with np.errstate(invalid="ignore"):
        return np.where(ok & (dp > dm), c, 0.0), np.where(ok & (dm > dp), c, 0.0)


def _cv_basis_size(
    cand: Candidates,
    cams: CameraTrack,
    parent: np.ndarray,
    kp: np.ndarray,
    radius: float,
    priors: tuple[np.ndarray | None, np.ndarray | None],
    opts: LimbOptions,
) -> tuple[int, dict[int, float]]:
    """Basis size by cross-validation: held-out frames' reprojection error.

    Each fold hides every ``cv_folds``-th observed frame, picks branches on the
    rest with the (fast) incumbent of the branch program, fits the basis and
    measures how well the held-out keypoints are predicted.
    """
    F = cand.n_frames
    obs = np.flatnonzero(cand.observed)
    k_max = max(opts.k_min, int(opts.k_max_fraction * F))
    ks = sorted(set(np.unique(np.geomspace(opts.k_min, k_max, num=opts.tuning.cv_basis_sizes).round().astype(int))))
    errors: dict[int, float] = {}
    pp, pm = priors
    for k in ks:
        theta = dct_basis(F, k)
        errs = []
        for fold in range(opts.cv_folds):
            held = obs[fold :: opts.cv_folds]
            train = Candidates(
                cand.mid, cand.ray, cand.half, cand.observed.copy(), cand.missed, cand.radius_needed
            )
            train.observed[held] = False
            if train.observed.sum() < k + 2:
                continue
            q, tr_idx = build_quadratic(train, theta, pp, pm)
            s = flip_descent(q, viterbi_incumbent(q))
            rel = np.full((F, 3), np.nan)
            rel[tr_idx] = q.mid + (s * q.half)[:, None] * q.ray
            coef, *_ = np.linalg.lstsq(theta[tr_idx], rel[tr_idx], rcond=None)
            pred = theta[held] @ coef
            pred *= radius / np.maximum(np.linalg.norm(pred, axis=1, keepdims=True), 1e-9)
            X = np.full((F, 3), np.nan)
            X[held] = parent[held] + pred
            uv = project_points(cams, X)[held]
            errs.append(np.nanmean(np.linalg.norm(uv - kp[held], axis=1)))
        errors[k] = float(np.mean(errs)) if errs else np.inf
    best = min(errors, key=lambda k: (errors[k], k))
    return best, errors


def _cv_free_basis(
    rel: np.ndarray, observed: np.ndarray, cams: CameraTrack, parent: np.ndarray, kp: np.ndarray, radius: float,
    theta_fine: np.ndarray, opts: LimbOptions,
) -> tuple[int, dict[int, float]]:
    """The unpenalised basis size of the refinement, by cross-validation on held-out frames.

    Each fold hides every ``cv_folds``-th observed frame, fits the angles of the chosen
    trajectory on the rest as the refinement's initial fit does (:func:`fit_spherical`: the
    coefficients beyond the candidate size pay their acceleration, the hidden frames theirs) and
    measures how far the hidden keypoints are from its prediction, in pixels. The angles and the
    pole are computed once (a fold only drops rows).
    """
    F, K = theta_fine.shape
    obs = np.flatnonzero(observed)
    R = pole_rotation(rel)
    th, ph = to_angles(rel, R)
    ridge = _ridge(opts, radius, theta_fine)
    ks = sorted({max(opts.k_min, min(int(round(f * F)), K)) for f in opts.free_k_fractions})
    errors: dict[int, float] = {}
    for k in ks:
        errs = []
        for fold in range(opts.cv_folds):
            held = obs[fold :: opts.cv_folds]
            if len(held) == 0 or len(obs) - len(held) < 2:
                continue
            train = observed.copy()
            train[held] = False
            a_th, a_ph = fit_angles(theta_fine, th, ph, train, accel_ridge=ridge, free_k=k)
            X = np.full((F, 3), np.nan)
            X[held] = parent[held] + from_angles(theta_fine[held] @ a_th, theta_fine[held] @ a_ph, radius, R)
            uv = project_points(cams, X)[held]
            e = np.linalg.norm(uv - kp[held], axis=1)
            if np.isfinite(e).any():
                errs.append(float(np.nanmean(e)))
        errors[k] = float(np.mean(errs)) if errs else np.inf
    best = min(errors, key=lambda k: (errors[k], k))
    return best, errors


def _ridge(opts: LimbOptions, radius: float, theta: np.ndarray) -> float:
    """Acceleration ridge of the initial angle fit, matched to the refinement's smoothness term.

    Converts ``accel_weight_px`` (pixels per metre per frame^2) into angle units with a typical
    ``tuning.px_per_m`` so the initial fit and the refinement trade smoothness against data alike.
    """
    px_per_m = opts.tuning.px_per_m
    return (opts.accel_weight_px * radius / px_per_m) ** 2 / radius**2 if opts.accel_weight_px > 0 else 0.0


def _length_from_rays(joint: str, cand: Candidates, anthropometric_m: float, opts: LimbOptions) -> float:
    """A bone length not given, from the data: a high percentile of the parent's distance to the rays.

    The ray through the keypoint passes at ``cand.radius_needed`` from the parent, at most the bone's
    length, and equal to it whenever the bone lies across the line of sight; a limb is seen so in a
    good share of any sequence (an arm hanging, a leg swinging past a side view), so the
    ``opts.length_percentile`` percentile of the distances measures the length, with the
    anthropometric one (from the height) as the bounds (``tuning.length_from_rays_range``). Subjects'
    proportions differ from the height's table, and a sphere that is too large puts the mirror
    candidates far apart and wrong. Not used for the head (neck to nose), which is seldom across the
    line of sight.
    """
    if not opts.length_percentile or joint == "head":
        return anthropometric_m
    need = cand.radius_needed[cand.observed]
    need = need[np.isfinite(need)]
    if len(need) < opts.tuning.length_min_rays:
        return anthropometric_m
    lo, hi = opts.tuning.length_from_rays_range
    return float(np.clip(np.percentile(need, opts.length_percentile), lo * anthropometric_m, hi * anthropometric_m))


def _solve(joint: str, setup: tuple, partner_rel: np.ndarray | None, body: np.ndarray | None,
           opts: LimbOptions) -> BranchSolution:
    """One limb's branch program, from its ``setup`` (candidates, length, prior costs, basis size,
    cross-validation, child hinge) and, for an upper arm (thigh), its partner's chosen direction."""
    cand, radius, pp, pm, k, _, hinge = setup
    if partner_rel is not None and pp is not None:
        qp, qm = _pair_costs(joint, cand, body, partner_rel, radius, opts)
        pp, pm = pp + qp, pm + qm
    if opts.program is Program.SEGMENTS:
        return solve_segments(cand, k, pp, pm, radius_m=radius, segment_cost=None if hinge is None else hinge.cost)
    return solve_branches(cand, dct_basis(cand.n_frames, k), pp, pm, max_nodes=opts.max_nodes)


def _chosen(setups: dict, sols: dict, joint: str | None) -> np.ndarray | None:
    """(F, 3) the candidate ``joint``'s program chose, relative to its parent; NaN where unseen; None
    if it has not been solved."""
    if joint not in sols:
        return None
    cand, sol = setups[joint][0], sols[joint]
    rel = cand.points(sol.sign.astype(float))
    return np.where((cand.observed & (sol.sign != 0))[:, None], rel, np.nan)


def reconstruct_limbs(
    cams: CameraTrack,
    keypoints: Keypoints2D,
    root: Motion,
    skeleton: Skeleton,
    options: LimbOptions = LimbOptions(),
    *,
    height_m: float = DEFAULT_HEIGHT_M,
) -> tuple[Motion, list[LimbResult]]:
    """All artraj15 joints over the sequence, from the root part.

    Args:
        cams: camera track (F frames, every frame posed).
        keypoints: 2D keypoints (F frames).
        root: the torso joints in world coordinates (F frames).
        skeleton: bone lengths; unknown ones come from ``height_m`` and are refined.
    Returns:
        motion with all joints (world frame, root units) and per-limb results.
    """
    F = keypoints.n_frames
    if cams.n_frames != F or root.n_frames != F:
        raise ValueError(f"frames disagree: keypoints {F}, cameras {cams.n_frames}, root {root.n_frames}")
    known = np.isfinite(skeleton.lengths_m)
    lengths = skeleton.filled(height_m)
    pos: dict[str, np.ndarray] = {j: root.joint(j) for j in TORSO if j in root.joints}
    missing_root = [j for j in TORSO if j not in pos]
    if missing_root:
        raise ValueError(f"the root part lacks {missing_root}")
    body = body_frames(pos) if options.prior is not PriorKind.NONE else None
    # every joint's rays once: a limb's own and, for a knee, its child's
    centers, rays_all = cams.rays_world(keypoints.points_px)
    rays_of = {j: rays_all[:, keypoints.joints.index(j)] for j in LIMB_JOINTS}
    results: dict[str, LimbResult] = {}
    implied: dict[str, np.ndarray] = {}  # wrist (ankle) points chosen by the elbow's (knee's) program
    levels = [[j for j in LIMB_JOINTS if PARENTS[j] in TORSO], [j for j in LIMB_JOINTS if PARENTS[j] not in TORSO]]
    for level in levels:
        terms, level_results = [], []
        setups = {}
        for joint in level:
            parent = PARENTS[joint]
            radius = float(lengths.length(joint))
            cand = ray_sphere_candidates(centers, rays_of[joint], pos[parent], radius)
            if not known[skeleton.joints.index(joint)]:
                measured = _length_from_rays(joint, cand, radius, options)
                if measured != radius:
                    radius = measured
                    cand = ray_sphere_candidates(centers, rays_of[joint], pos[parent], radius)
            grand = PARENTS[parent]
            grand_bone = None if grand is None else pos[parent] - pos[grand]
            child = None
            if joint in CHILD:
                child = (pos[parent], centers, rays_of[CHILD[joint]], float(lengths.length(CHILD[joint])))
            pp, pm = _priors(joint, cand, body, grand_bone, radius, options, child, {j: pos[j] for j in TORSO},
                             pos[parent], cams.up_world)
            hint = _depth_hint_px(keypoints, joint, parent, options)
            if hint is not None:
                hp, hm = depth_hint_costs(cand, cams, pos[parent], hint, radius, options)
                pp, pm = (hp, hm) if pp is None else (pp + hp, pm + hm)
            if joint in implied and pp is not None and options.parent_choice_weight > 0:
                ip, im = _implied_costs(cand, pos[parent], implied[joint], radius, options.parent_choice_weight)
                pp, pm = pp + ip, pm + im
            if options.k is not None:
                k, cv = min(options.k, F), {}
            elif options.program is Program.SEGMENTS:
                k, cv = max(options.k_min, int(round(options.k_max_fraction * F))), {}
            else:
                k, cv = _cv_basis_size(cand, cams, pos[parent], keypoints.joint(joint), radius, (pp, pm), options)
            hinge = None
            if options.program is Program.SEGMENTS and child is not None and body is not None:
                child_hint = _depth_hint_px(keypoints, CHILD[joint], joint, options)
                hinge = _ChildHinge(joint, cand, child, body, options, cams.up_world,
                                    None if child_hint is None else (cams, child_hint))
            setups[joint] = (cand, radius, pp, pm, k, cv, hinge)

        sols: dict[str, BranchSolution] = {}
        pairing = options.pair_prior if (options.prior is PriorKind.LEARNED and body is not None) else PairMode.OFF
        has_pair = getattr(options.pose_prior, "has_pair", None)
        paired = {j: p for j, p in PARTNER.items() if pairing is not PairMode.OFF and has_pair and has_pair(j)}
        for joint in level:  # in order: a limb's partner, if solved already, conditions it
            sols[joint] = _solve(joint, setups[joint], _chosen(setups, sols, paired.get(joint)), body, options)
        if pairing is PairMode.TWO_PASS:  # again, each paired limb given its partner's latest choice (the
            # first of a pair was solved alone; coordinate descent on the pair's joint cost)
            for joint in level:
                if joint in paired:
                    sols[joint] = _solve(joint, setups[joint], _chosen(setups, sols, paired[joint]), body, options)

        for joint in level:
            parent = PARENTS[joint]
            kp = keypoints.joint(joint)
            cand, radius, pp, pm, k, cv, hinge = setups[joint]
            sol = sols[joint]
            if hinge is not None:
                implied[CHILD[joint]] = hinge.implied_child(sol.segments, sol.segment_sign)
            theta = dct_basis(F, k)
            rel = cand.points(sol.sign.astype(float))
            theta_fine = theta
            if options.refine and options.refine_k_fraction * F > k:
                theta_fine = dct_basis(F, int(round(options.refine_k_fraction * F)))
            if options.program is Program.SEGMENTS and options.k is None and options.refine:
                k, cv = _cv_free_basis(rel, cand.observed, cams, pos[parent], kp, radius, theta_fine, options)
            sph = fit_spherical(rel, theta_fine, radius, accel_ridge=_ridge(options, radius, theta_fine), free_k=k)
            refine_r = not bool(known[skeleton.joints.index(joint)])
            terms.append(LimbTerm(pos[parent], kp, theta_fine, sph, refine_r, radius, free_k=k))
            level_results.append(
                LimbResult(
                    joint, parent, k, radius, refine_r, np.full((F, 3), np.nan), sol, int(cand.observed.sum()),
                    int(cand.missed.sum()), options.miss_policy.value, options.prior.value, cv,
                )
            )
        if options.refine:
            trajs, rms = refine_level(cams, terms, f_scale_px=options.f_scale_px, accel_weight_px=options.accel_weight_px)
        else:
            trajs = [t.init for t in terms]
            rms = [float("nan")] * len(terms)
        for term, traj, res, rms_px in zip(terms, trajs, level_results, rms):
            X = term.parent_world + traj.relative(term.basis)
            pos[res.joint] = X
            res.positions_world = X
            res.radius_m = traj.radius_m
            res.k_refine = term.basis.shape[1]
            if not np.isfinite(rms_px):
                uv = project_points(cams, X)
                m = np.all(np.isfinite(term.keypoints_px), axis=1)
                rms_px = float(np.sqrt(np.mean(np.sum((uv[m] - term.keypoints_px[m]) ** 2, axis=1))))
            res.reprojection_rms_px = rms_px
            obs = np.all(np.isfinite(term.keypoints_px), axis=1)
            res.reconstructibility = reconstructibility(centers, term.parent_world, X, term.basis, obs)
            results[res.joint] = res
    joints = skeleton.joints
    X = np.stack([pos[j] for j in joints], axis=1)
    diag = {"limbs": {j: results[j].diagnostics() for j in LIMB_JOINTS}, "options": _options_dict(options)}
    return Motion(X, keypoints.fps, joints, root.units, diag), [results[j] for j in LIMB_JOINTS]


def _options_dict(o: LimbOptions) -> dict:
    return {
        "prior": o.prior.value,
        "program": o.program.value,
        "prior_weight": o.prior_weight,
        "basis_size": o.k if o.k is not None else "cross-validation",
        "miss_policy": o.miss_policy.value,
        "refine": o.refine,
        "f_scale_px": o.f_scale_px,
        "parent_choice_weight": o.parent_choice_weight,
        "length_percentile": o.length_percentile,
        "depth_weight": o.depth_weight,
        **({"depth_scale": o.depth_scale, "depth_sigma": o.depth_sigma} if o.depth_weight > 0 else {}),
        **({"learned_weight": o.learned_weight, "learned_limits": o.learned_limits,
            "pair_prior": o.pair_prior.value, "pair_weight": o.pair_weight,
            "pair_tables": sorted(getattr(o.pose_prior, "log_pair", None) or []),
            "pose_prior": getattr(o.pose_prior, "source", {}).get("name")}
           if o.prior is PriorKind.LEARNED else {}),
    }
