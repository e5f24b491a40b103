"""``artraj smooth RUN``: the smoothing factor graph (GTSAM) on the limb stage's output.

By default the graph is over the rigid skeleton (the root's pose, the joint
rotations and one length per bone, left and right bones sharing one unless
``--asymmetric-lengths``, :mod:`artraj.core.smoothing`), and
``motion.json`` also carries the skeleton (rest offsets, length sigmas) and
every frame's joint rotations; ``--free-points`` smooths free 3-D points
with soft bone lengths instead (the graph before issue 21).

Reads ``motion_limbs.json``, the limb stage's result, ``keypoints2d.json``,
the latest cameras and, when present, the latest skeleton (bone lengths;
unknown ones are taken as the median over frames of the limb result; the
latest files are the root stage's ``cameras_metric.json`` and
``skeleton_fitted.json``, else ``cameras.json`` and ``skeleton.json``:
:class:`artraj.pipeline.formats.RunFolder`). In a run folder of the old layout
without ``motion_limbs.json``, an unsmoothed ``motion.json`` (the old limb
stage's output) is the input, and moves to ``motion_limbs.json`` when the
smoothed one is written. Writes ``motion.json``: the smoothed
joints with ``sigma_m`` (marginal standard deviation, metres) per joint and
frame, the limb stage's diagnostics, and ``diagnostics.smoothing`` (factor
counts, graph error before and after, iterations, reprojection RMS and
jitter before and after, seconds, every option). The limb result is never
overwritten, so smoothing can be re-run with other settings from it. Records its time in
``RUN/timings.json``.
"""

from __future__ import annotations

import argparse
import logging
import time
from dataclasses import dataclass
from pathlib import Path

from artraj.core.smoothing import FREE_JERK_MPS3, RIGID_JERK_MPS3, SmoothingOptions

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
    sigma_jerk: float | None = option(None, f"joint jerk sigma at smoothing 1, m/s^3 (default {RIGID_JERK_MPS3:g} "
                                            f"on the rigid skeleton, {FREE_JERK_MPS3:g} with --free-points)")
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
                                      "the rigid skeleton (joint rotations, one length per bone or pair); "
                                      "motion.json then has no rotations")
    sigma_length_m: float = option(_D.sigma_length_m, "rigid skeleton: prior of each bone length to its given "
                                                      "length, metres (default %(default)g)")
    asymmetric_lengths: bool = option(False, "rigid skeleton: a length for each bone, left and right apart, instead "
                                             "of one for each left-right pair (hips, shoulders, upper arms, "
                                             "forearms, thighs, shanks)")

    def smoothing_options(self) -> SmoothingOptions:
        """The core's options (its other fields at their defaults); a value it refuses is an InputError."""
        from .errors import InputError

        # the core's field for each flag that is not named after it, so that a refusal names the flag
        renamed = {"sigma_jerk_mps3": "--sigma-jerk", "marginals": "--no-marginals", "rigid": "--free-points",
                   "symmetric_lengths": "--asymmetric-lengths"}
        try:
            return SmoothingOptions(smoothing=self.smoothing, sigma_px=self.sigma_px,
                                    sigma_jerk_mps3=self.sigma_jerk, jerk_huber_k=self.jerk_huber_k,
                                    jerk_reweights=self.jerk_reweights, huber_k=self.huber_k,
                                    prior_noise_factor=self.prior_noise_factor, sigma_bone_m=self.sigma_bone_m,
                                    sigma_prior_m=self.sigma_prior_m, marginals=not self.no_marginals,
                                    rigid=not self.free_points, symmetric_lengths=not self.asymmetric_lengths,
                                    sigma_length_m=self.sigma_length_m)
        except ValueError as e:
            message = str(e)
            field = message.split("=", 1)[0].strip()
            flag = renamed.get(field, "--" + field.replace("_", "-"))
            raise InputError(f"option {flag}: {message}") from None


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("run", type=Path, help="run folder")
    add_dataclass_arguments(p, Config)


def run_stage(config: Config, run_dir: Path) -> Path:
    """Smooth a run folder's limb result; returns the motion.json written."""
    import numpy as np

    from artraj.core.skeleton import bone_lengths_from_positions
    from artraj.core.smoothing import smooth_motion
    from artraj.core.tracks import Keypoints2D

    from .atomic import write_bytes_atomic
    from .checks import smooth_inputs
    from .errors import InputError
    from .formats import (
        RunFolder,
        check_same_frames,
        read_cameras,
        read_keypoints2d,
        read_motion,
        read_motion_rig,
        read_skeleton,
        write_motion,
    )
    from .timings import record_stage

    t0 = time.perf_counter()
    options = config.smoothing_options()
    run = RunFolder(run_dir)
    limbs_path = run.limb_result()  # motion_limbs.json; an old-layout folder's unsmoothed motion.json
    if not limbs_path.exists():
        raise InputError(f"{run.motion_limbs}: missing (run `artraj limbs {run_dir}` first)")
    if limbs_path == run.motion:
        read_motion_rig(run.motion)  # a broken rig is refused like any other broken field
        if "smoothing" in read_motion(run.motion).diagnostics:
            raise InputError(f"{run.motion}: already smoothed and {run.motion_limbs} is missing: "
                             f"re-run `artraj limbs {run_dir}` to get the unsmoothed input back")
    cams_path, skel_path = run.latest_cameras(), run.latest_skeleton()
    for path in (run.keypoints2d, cams_path):
        if not path.exists():
            raise InputError(f"{path}: missing (the smoothing stage needs keypoints2d and cameras)")
    limbs = read_motion(limbs_path)
    kp = read_keypoints2d(run.keypoints2d)
    cams = read_cameras(cams_path)
    check_same_frames(str(limbs_path), limbs.n_frames, str(run.keypoints2d), kp.n_frames)
    check_same_frames(str(limbs_path), limbs.n_frames, str(cams_path), cams.n_frames)
    smooth_inputs(run, kp, cams, cams_path)  # one image; a pose wherever there are keypoints
    if limbs.units != "m" or cams.units != "m":
        raise InputError(f"{limbs_path}: units {limbs.units!r}, {cams_path}: units {cams.units!r}; "
                         "expected 'm' for both (the smoothing sigmas are in metres)")
    X = limbs.positions_world
    never = [j for i, j in enumerate(limbs.joints) if not np.isfinite(X[:, i]).all(axis=1).any()]
    if never:
        raise InputError(f"{limbs_path}: joints {never} have no position in any frame, expected at least one")

    # Keypoints in the motion's joint order; a joint without keypoints gets no reprojection factor.
    pts = np.full((kp.n_frames, len(limbs.joints), 2), np.nan)
    scores = np.full((kp.n_frames, len(limbs.joints)), np.nan)
    for i, j in enumerate(limbs.joints):
        if j in kp.joints:
            pts[:, i] = kp.joint(j)
            scores[:, i] = kp.scores[:, kp.joints.index(j)]
    kp = Keypoints2D(pts, scores, kp.image_size, kp.fps, limbs.joints)

    lengths = bone_lengths_from_positions(X, limbs.joints)
    if skel_path.exists():
        skel = read_skeleton(skel_path)
        for i, j in enumerate(limbs.joints):
            if j in skel.joints and np.isfinite(skel.length(j)):
                lengths[i] = skel.length(j)

    result = smooth_motion(limbs, cams, kp, lengths, options)
    if limbs_path == run.motion:  # old layout: the old limb stage's file moves to its name, bytes unchanged
        write_bytes_atomic(run.motion_limbs, run.motion.read_bytes())  # atomic: with motion.json, all or none
        log.info("%s: the old limb stage's result, moved to %s (docs/formats.md, old run folders)",
                 run.motion, run.motion_limbs.name)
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
