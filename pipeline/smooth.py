"""``artraj smooth RUN``: the smoothing factor graph (GTSAM) on the limb stage's output.

By default the graph is over the rigid skeleton (the root's pose, the joint
rotations and one length per bone, :mod:`artraj.smoothing`), and
``motion.json`` also carries the skeleton (rest offsets, length sigmas) and
every frame's joint rotations; ``--free-points`` smooths free 3-D points
with soft bone lengths instead (the graph before issue 21).

Reads ``motion_limbs.json``, the limb stage's result (a ``motion.json``
that is not smoothed, i.e. just written by the limb stage, is first copied
there, replacing an older one), ``keypoints2d.json``, ``cameras.json`` and, when
present, ``skeleton.json`` (bone lengths; unknown ones are taken as the
median over frames of the limb result). Writes ``motion.json``: the smoothed
joints with ``sigma_m`` (marginal standard deviation, metres) per joint and
frame, the limb stage's diagnostics, and ``diagnostics.smoothing`` (factor
counts, graph error before and after, iterations, reprojection RMS and
jitter before and after, seconds, every option). A smoothed
``motion.json`` is never taken as input, so smoothing can be re-run with
other settings from the same limb result. Records its time in
``RUN/timings.json``.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from artraj.smoothing import SmoothingOptions

from .options import add_dataclass_arguments, config_from_args, config_to_dict, option

HELP = "smooth the 3D joints with a GTSAM factor graph"
log = logging.getLogger(__name__)

_D = SmoothingOptions()  # the defaults are the core's


@dataclass(frozen=True, kw_only=True)
class Config:
    """The smoothing stage's options: ``artraj smooth``'s flags, the ``[smooth]`` table of a configuration."""

    smoothing: float = option(_D.smoothing, "smoothing factor: divides the jerk sigma; 0 = no smoothness factors "
                                            "(default %(default)g)")
    sigma_px: float = option(_D.sigma_px, "keypoint noise, pixels (default %(default)g)")
    sigma_jerk: float = option(_D.sigma_jerk_mps3, "joint jerk sigma at smoothing 1, m/s^3 (default %(default)g)")
    jerk_huber_k: float = option(_D.jerk_huber_k, "Huber threshold of the jerk, in jerk sigmas; 0 = plain least "
                                                  "squares (default %(default)g)")
    jerk_reweights: int = option(_D.jerk_reweights, "re-solves with the jerk's Huber weights updated "
                                                    "(default %(default)s)")
    huber_k: float = option(_D.huber_k, "Huber threshold of the reprojection, in sigma-px (default %(default)g)")
    sigma_bone_m: float = option(_D.sigma_bone_m, "bone-length sigma, metres (default %(default)g)")
    sigma_prior_m: float = option(_D.sigma_prior_m, "prior to the limb result where it has no sigma_m, metres "
                                                    "(default %(default)g)")
    prior_noise_factor: float = option(_D.prior_noise_factor,
                                       "prior to the limb result at least this many times its own measured "
                                       "frame-to-frame noise; 0 = always --sigma-prior-m (default %(default)g)")
    no_marginals: bool = option(False, "skip the marginal standard deviations")
    free_points: bool = option(False, "smooth free 3-D points with soft bone lengths (--sigma-bone-m) instead of "
                                      "the rigid skeleton (joint rotations, one length per bone); motion.json then "
                                      "has no rotations")

    def smoothing_options(self) -> SmoothingOptions:
        """The core's options (its other fields at their defaults); a value it refuses is an InputError."""
        from .errors import InputError

        try:
            return SmoothingOptions(smoothing=self.smoothing, sigma_px=self.sigma_px,
                                    sigma_jerk_mps3=self.sigma_jerk, jerk_huber_k=self.jerk_huber_k,
                                    jerk_reweights=self.jerk_reweights, huber_k=self.huber_k,
                                    prior_noise_factor=self.prior_noise_factor, sigma_bone_m=self.sigma_bone_m,
                                    sigma_prior_m=self.sigma_prior_m, marginals=not self.no_marginals,
                                    rigid=not self.free_points)
        except ValueError as e:
            raise InputError(f"option: {e}") from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)


def run_stage(config: Config, run_dir: Path) -> Path:
    """Smooth a run folder's limb result; returns the motion.json written."""
    import numpy as np
    from artraj.skeleton import bone_lengths_from_positions
    from artraj.smoothing import smooth_motion
    from artraj.tracks import Keypoints2D
    from .atomic import write_bytes_atomic
    from .errors import InputError
    from .formats import RunFolder, check_same_frames, read_cameras, read_keypoints2d, read_motion, read_skeleton
    from .formats import read_motion_rig, write_motion
    from .checks import smooth_inputs
    from .timings import record_stage

    t0 = time.perf_counter()
    options = config.smoothing_options()
    run = RunFolder(run_dir)
    # motion.json without diagnostics.smoothing is a fresh limb result (the limb stage writes motion.json):
    # it becomes motion_limbs.json, replacing an older one. A smoothed motion.json is never taken as input.
    fresh = run.motion.exists() and "smoothing" not in read_motion(run.motion).diagnostics
    if run.motion.exists():
        read_motion_rig(run.motion)  # a broken rig is refused like any other broken field
    if fresh:
        write_bytes_atomic(run.motion_limbs, run.motion.read_bytes())
        log.info("kept the limb result as %s", run.motion_limbs)
    elif not run.motion_limbs.exists():
        if not run.motion.exists():
            raise InputError(f"{run.motion_limbs}: missing, and so is {run.motion} (run `artraj limbs {run_dir}` first)")
        raise InputError(f"{run.motion}: already smoothed and {run.motion_limbs} is missing: "
                         f"re-run `artraj limbs {run_dir}` to get the unsmoothed input back")
    for path in (run.keypoints2d, run.cameras):
        if not path.exists():
            raise InputError(f"{path}: missing (the smoothing stage needs keypoints2d and cameras)")
    limbs = read_motion(run.motion_limbs)
    kp = read_keypoints2d(run.keypoints2d)
    cams = read_cameras(run.cameras)
    check_same_frames(str(run.motion_limbs), limbs.n_frames, str(run.keypoints2d), kp.n_frames)
    check_same_frames(str(run.motion_limbs), limbs.n_frames, str(run.cameras), cams.n_frames)
    smooth_inputs(run, kp, cams)
    if limbs.units != "m" or cams.units != "m":
        raise InputError(f"{run.motion_limbs}: units {limbs.units!r}, {run.cameras}: units {cams.units!r}; "
                         "expected 'm' for both (the smoothing sigmas are in metres)")
    X = limbs.positions_world
    never = [j for i, j in enumerate(limbs.joints) if not np.isfinite(X[:, i]).all(axis=1).any()]
    if never:
        raise InputError(f"{run.motion_limbs}: joints {never} have no position in any frame, expected at least one")

    # Keypoints in the motion's joint order; a joint without keypoints gets no reprojection factor.
    pts = np.full((kp.n_frames, len(limbs.joints), 2), np.nan)
    scores = np.full((kp.n_frames, len(limbs.joints)), np.nan)
    for i, j in enumerate(limbs.joints):
        if j in kp.joints:
            pts[:, i] = kp.joint(j)
            scores[:, i] = kp.scores[:, kp.joints.index(j)]
    kp = Keypoints2D(pts, scores, kp.image_size, kp.fps, limbs.joints)
    seen_unposed = np.flatnonzero(~cams.valid & kp.seen.any(axis=1))
    if len(seen_unposed):
        log.warning("%s: %d frames have keypoints but no camera (first: frame %d); they are bridged",
                    run.cameras, len(seen_unposed), seen_unposed[0])

    lengths = bone_lengths_from_positions(X, limbs.joints)
    if run.skeleton.exists():
        skel = read_skeleton(run.skeleton)
        for i, j in enumerate(limbs.joints):
            if j in skel.joints and np.isfinite(skel.length(j)):
                lengths[i] = skel.length(j)

    result = smooth_motion(limbs, cams, kp, lengths, options)
    result.diagnostics["config"] = config_to_dict(config)  # the [smooth] options as given (options: the core's)
    out = write_motion(run.motion, result.motion, result.rig)
    seconds = time.perf_counter() - t0
    record_stage(run.root, "smooth", seconds)
    d = result.diagnostics
    # a figure is None when nothing was measured (no keypoint in any frame: no reprojection)
    fig = {k: "n/a" if d[k] is None else f"{d[k]:.{p}f}" for k, p in (
        ("reprojection_rms_px_before", 2), ("reprojection_rms_px_after", 2), ("jitter_mps3_before", 0),
        ("jitter_mps3_after", 0))}
    log.info("smoothed %d frames x %d joints in %d iterations: reprojection %s -> %s px, "
             "jitter %s -> %s m/s^3, %d bridged frames", limbs.n_frames, len(limbs.joints), d["iterations"],
             *fig.values(), d["bridged_frames"])
    if result.rig is not None:
        log.info("rigid skeleton: bone lengths %s mm (+- marginal sigma)", ", ".join(
            f"{j} {1e3 * L:.1f}" + ("" if not np.isfinite(s) else f" +- {1e3 * s:.1f}")
            for j, L, s in zip(limbs.joints[1:], result.rig.lengths_m[1:], result.rig.length_sigma_m[1:])))
    log.info("wrote %s in %.1f s", out, seconds)
    return out


def run(args: argparse.Namespace) -> int:
    run_stage(config_from_args(Config, args), args.run)
    return 0
