"""Where the learned prior's error comes from on the development split (issue 19).

``python -m benchmarks.prior_diag [--jobs 2] [--out FILE]`` runs the dev split's scenes (as
``python -m benchmarks prior --split dev`` builds them) through the limb stage with the learned
prior three ways:

- ``learned``: as shipped;
- ``oracle_signs``: every limb's branch signs replaced, after its program, by the candidate
  nearest the truth around the parent as reconstructed; everything downstream (the refinement
  basis, its acceleration penalty, the next level) kept: the error the refinement adds to right
  choices;
- ``oracle_upper``: the same for the head, elbows and knees only (wrists and ankles by their
  own programs).

Per scene and joint it records the mean error, the share of decisive frames (half chord >= tau r)
on the right branch, and how the wrong decisive frames sit in the program's segments: in a
segment mostly wrong (a whole mirrored segment, >= 80% of its frames), partly wrong, or mostly
right (scattered frames). The per-frame candidate nearest the truth around the reconstructed
parent (no basis) is recorded too. The summary prints tables by family and joint.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np

from artraj.core import limbs as L
from artraj.core.skeleton import JOINTS, LIMB_JOINTS
from artraj.core.synthetic import CameraKind
from artraj.pipeline.corpus import load_corpus

from .limbs import oracle
from .pool import pool_map
from .prior import (
    WINDOW_FRAMES,
    WINDOWS_PER_FAMILY,
    ScenePoint,
    _fit_priors,
    _options,
    _seed,
    make_folds,
    scene_of,
    select_windows,
)

MODES = ("learned", "oracle_signs", "oracle_upper")
UPPER = ("head", "l_elbow", "r_elbow", "l_knee", "r_knee")


def _run_mode(scene, skel, root, opts, truth, override):
    log: dict[str, dict] = {}
    parents: dict[int, np.ndarray] = {}
    orig_rsc, orig_solve = L.ray_sphere_candidates, L._solve

    def rsc(centers, rays, parent, radius):
        c = orig_rsc(centers, rays, parent, radius)
        parents[id(c)] = parent
        return c

    def solve(joint, setup, partner_rel, body, o):
        sol = orig_solve(joint, setup, partner_rel, body, o)
        cand = setup[0]
        parent = parents[id(cand)]
        true_rel = truth[:, JOINTS.index(joint)] - parent
        F = cand.n_frames
        dp = np.linalg.norm(cand.points(np.ones(F)) - true_rel, axis=1)
        dm = np.linalg.norm(cand.points(-np.ones(F)) - true_rel, axis=1)
        osign = np.where(dp <= dm, 1, -1).astype(np.int8)
        _, radius, pp, pm, _, _, hinge = setup
        if partner_rel is not None and pp is not None:
            qp, qm = L._pair_costs(joint, cand, body, partner_rel, radius, o)
            pp, pm = pp + qp, pm + qm
        # per wrong segment: does the segment's own cost (prior, hinge) prefer the wrong sign?
        fault = {"prior": 0, "link": 0}
        half = np.nan_to_num(cand.half)
        dec = cand.observed & (half >= L.TAU_FRACTION * radius)
        for (a, b), s in zip(getattr(sol, "segments", []), getattr(sol, "segment_sign", [])):
            d = dec[a:b]
            if not d.any() or pp is None:
                continue
            right = 1 if (osign[a:b][d] == 1).mean() >= 0.5 else -1
            if right == s:
                continue
            frames = np.zeros(F, bool)
            frames[a:b] = cand.observed[a:b]

            own = {sg: float(np.sum((pp if sg > 0 else pm)[frames]))
                   + (hinge.cost(frames, sg) if hinge is not None else 0.0) for sg in (1, -1)}
            fault["prior" if own[s] <= own[right] else "link"] += int((d & (osign[a:b] != s)).sum())
        log[joint] = {"sol": sol, "cand": cand, "osign": osign, "radius": setup[1], "parent": parent,
                      "raw": np.minimum(dp, dm), "fault": fault}
        if override(joint):
            sol = replace(sol, sign=np.where(sol.sign != 0, osign, 0).astype(np.int8))
        return sol

    L.ray_sphere_candidates, L._solve = rsc, solve
    try:
        est, _ = L.reconstruct_limbs(scene.cameras, scene.keypoints, root, skel, opts)
    finally:
        L.ray_sphere_candidates, L._solve = orig_rsc, orig_solve
    out = {}
    for j in LIMB_JOINTS:
        i = JOINTS.index(j)
        err = np.linalg.norm(est.positions_world[:, i] - truth[:, i], axis=1)
        g = log[j]
        cand, sol, osign, r = g["cand"], g["sol"], g["osign"], g["radius"]
        half = np.nan_to_num(cand.half)
        dec = cand.observed & (half >= L.TAU_FRACTION * r)
        chosen = sol.sign  # the program's own, before any override
        wrong = dec & (chosen != osign) & (chosen != 0)
        cats = {"whole": 0, "partial": 0, "scattered": 0, "outside": 0}
        in_seg = np.zeros(len(half), bool)
        for a, b in getattr(sol, "segments", []):
            in_seg[a:b] = True
            d = dec[a:b]
            if not d.any():
                continue
            w = wrong[a:b][d]
            frac = w.mean()
            key = "whole" if frac >= 0.8 else ("partial" if frac > 0.2 else "scattered")
            cats[key] += int(w.sum())
        cats["outside"] = int((wrong & ~in_seg).sum())
        out[j] = {"mm": 1000 * float(np.nanmean(err)), "dec": int(dec.sum()), "wrong": int(wrong.sum()),
                  "wrong_mm": 1000 * float(np.sum(err[wrong]) / len(err)),
                  "sep_mm": 1000 * float(np.sum(2 * half[wrong]) / len(err)),
                  "raw_mm": 1000 * float(np.nanmean(np.where(cand.observed, g["raw"], np.nan))),
                  "segments": len(getattr(sol, "segments", [])), **cats,
                  "fault_prior": g["fault"]["prior"], "fault_link": g["fault"]["link"]}
    return out


def run_diag(p: ScenePoint) -> dict:
    scene, truth, lengths, skel, root = scene_of(p)
    opts = _options("learned", p.prior_path, p.learned_options)
    rec = {"family": p.family, "clip": p.clip, "start": p.start, "kind": p.kind.value, "modes": {}}
    overrides = {"learned": lambda j: False, "oracle_signs": lambda j: True, "oracle_upper": lambda j: j in UPPER}
    for mode in p.methods:
        rec["modes"][mode] = _run_mode(scene, skel, root, opts, truth, overrides[mode])
    oe = oracle(scene, lengths)
    rec["oracle"] = {j: 1000 * float(np.nanmean(oe[:, JOINTS.index(j)])) for j in LIMB_JOINTS}
    return rec


def headline(recs: list[dict], mode: str = "learned") -> str:
    """Family-weighted figures as ``python -m benchmarks prior`` gives them (one fold)."""
    fams = sorted({r["family"] for r in recs})

    def fam_mean(keep):
        vals = [float("nan")] if not any(keep(r) for r in recs) else []
        for f in fams:
            rs = [r for r in recs if r["family"] == f and keep(r)]
            if rs:
                vals.append(np.mean([np.mean([r["modes"][mode][j]["mm"] for j in LIMB_JOINTS]) for r in rs]))
        return float(np.mean(vals)), vals

    a, per = fam_mean(lambda r: True)
    mv, _ = fam_mean(lambda r: r["kind"] in ("orbit90", "walkby"))
    st, _ = fam_mean(lambda r: r["kind"].startswith("stationary"))
    return (f"{mode}: all {a:.1f} | " + " | ".join(f"{f} {v:.1f}" for f, v in zip(fams, per))
            + f" | moving {mv:.1f} | stationary {st:.1f}")


def summarize(recs: list[dict]) -> str:
    lines = [headline(recs)]
    if "oracle_signs" not in recs[0]["modes"]:
        return lines[0]
    fams = sorted({r["family"] for r in recs})

    def mean_mm(rs, mode, joints=LIMB_JOINTS):
        if mode == "oracle":
            return float(np.mean([np.mean([r["oracle"][j] for j in joints]) for r in rs]))
        return float(np.mean([np.mean([r["modes"][mode][j]["mm"] for j in joints]) for r in rs]))

    lines.append("| family | learned | oracle signs, refined | oracle upper only | per-frame oracle | raw oracle sign at recon parent |")
    lines.append("|---|---|---|---|---|---|")
    for f in fams + ["all"]:
        rs = [r for r in recs if f == "all" or r["family"] == f]
        raw = float(np.mean([np.mean([r["modes"]["oracle_signs"][j]["raw_mm"] for j in LIMB_JOINTS]) for r in rs]))
        lines.append(f"| {f} | {mean_mm(rs, 'learned'):.1f} | {mean_mm(rs, 'oracle_signs'):.1f} | "
                     f"{mean_mm(rs, 'oracle_upper'):.1f} | {mean_mm(rs, 'oracle'):.1f} | {raw:.1f} |")
    lines.append("")
    lines.append("Per joint (learned mm / oracle-signs mm / right share of decisive frames), all scenes; then dance, sports:")
    groups = {"head": ["head"], "elbows": ["l_elbow", "r_elbow"], "wrists": ["l_wrist", "r_wrist"],
              "knees": ["l_knee", "r_knee"], "ankles": ["l_ankle", "r_ankle"]}
    def group_table(cell) -> None:
        """A row per family, a column per joint group: ``cell(scenes, joints)``."""
        lines.append("| family | " + " | ".join(groups) + " |")
        lines.append("|---|" + "---|" * len(groups))
        for f in fams + ["all"]:
            rs = [r for r in recs if f == "all" or r["family"] == f]
            lines.append(f"| {f} | " + " | ".join(cell(rs, js) for js in groups.values()) + " |")

    def sum_of(rs, js, mode, key):
        return sum(r["modes"][mode][j].get(key, 0) for r in rs for j in js)

    def errors_and_share(rs, js):
        lm = np.mean([r["modes"]["learned"][j]["mm"] for r in rs for j in js])
        om = np.mean([r["modes"]["oracle_signs"][j]["mm"] for r in rs for j in js])
        share = 1 - sum_of(rs, js, "learned", "wrong") / max(sum_of(rs, js, "learned", "dec"), 1)
        return f"{lm:.1f} / {om:.1f} / {share:.2f}"

    group_table(errors_and_share)
    lines.append("")
    lines.append("Wrong decisive frames by segment (learned): whole (>=80% of segment wrong) / partial / scattered / outside segments")
    lines.append("| family | joints | whole | partial | scattered | outside | wrong frames | segments per limb |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for f in fams + ["all"]:
        rs = [r for r in recs if f == "all" or r["family"] == f]
        for gname, js in [("upper", list(UPPER)), ("lower", ["l_wrist", "r_wrist", "l_ankle", "r_ankle"])]:
            tot = {k: sum(r["modes"]["learned"][j][k] for r in rs for j in js)
                   for k in ("whole", "partial", "scattered", "outside", "wrong")}
            n = max(tot["wrong"], 1)
            segs = np.mean([r["modes"]["learned"][j]["segments"] for r in rs for j in js])
            lines.append(f"| {f} | {gname} | {tot['whole'] / n:.2f} | {tot['partial'] / n:.2f} | "
                         f"{tot['scattered'] / n:.2f} | {tot['outside'] / n:.2f} | {tot['wrong']} | {segs:.1f} |")
    lines.append("")
    lines.append("Wrong segments' decisive frames (learned): the segment's own costs prefer the wrong sign (prior) "
                 "or the right one (the chain's crossing terms overrule):")
    group_table(lambda rs, js: f"{sum_of(rs, js, 'learned', 'fault_prior')} / {sum_of(rs, js, 'learned', 'fault_link')}")
    lines.append("")
    lines.append("Worst scenes (learned - oracle signs refined, mm):")
    worst = sorted(recs, key=lambda r: -(mean_mm([r], "learned") - mean_mm([r], "oracle_signs")))[:12]
    for r in worst:
        per = {j: r["modes"]["learned"][j]["mm"] - r["modes"]["oracle_signs"][j]["mm"] for j in LIMB_JOINTS}
        top = sorted(per, key=lambda j: -per[j])[:3]
        lines.append(f"- {r['family']} {r['clip']}@{r['start']} {r['kind']}: learned {mean_mm([r], 'learned'):.1f}, "
                     f"oracle signs {mean_mm([r], 'oracle_signs'):.1f}, oracle {mean_mm([r], 'oracle'):.1f}; "
                     + ", ".join(f"{j} +{per[j]:.0f}" for j in top))
    return "\n".join(lines)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--corpus", type=Path, required=True)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("/tmp/prior19/diag.json"))
    ap.add_argument("--prior", type=Path, default=Path("/tmp/prior19/dev_prior.pkl"),
                    help="the dev split's fitted prior (fitted and saved here if absent)")
    ap.add_argument("--option", action="append", default=[], help="LimbOptions FIELD=VALUE for learned")
    ap.add_argument("--summary", action="store_true", help="only summarise --out")
    ap.add_argument("--modes", default=",".join(MODES))
    ap.add_argument("--family-power", type=float, default=0.0,
                    help="training clips repeated about (frames of the largest family / frames of theirs) ** power times")
    ap.add_argument("--fit", action="append", default=[], help="PosePrior.fit KEY=VALUE (a prior fitted for it)")
    a = ap.parse_args(argv)
    if a.summary:
        print(summarize(json.loads(a.out.read_text())))
        return
    from .prior import parse_learned_options

    data = load_corpus(a.corpus)
    fold = make_folds(data.subjects(), "dev")[0]
    a.prior.parent.mkdir(parents=True, exist_ok=True)
    if a.fit:
        from artraj.core.pose_prior import PosePrior
        from artraj.pipeline.prior import DEFAULT_STEP

        kw = {}
        for item in a.fit:
            k, _, v = item.partition("=")
            try:
                kw[k] = float(v)
            except ValueError:
                kw[k] = tuple(v.split("+")) if k == "pairs" else v
        if a.family_power:
            kw["_fp"] = a.family_power
        a.prior = a.prior.with_name("prior_" + "_".join(f"{k}-{'+'.join(v) if isinstance(v, tuple) else v}" for k, v in sorted(kw.items())) + ".pkl")
        if not a.prior.exists():
            import pickle

            train = load_corpus(a.corpus, subjects=set(fold.train))
            kw.pop("_fp", None)
            frames = {}
            for c in train.clips:
                frames[c.family] = frames.get(c.family, 0) + c.n_frames
            top = max(frames.values())
            motions = []
            for c in train.clips:
                motions += [c.positions_world[::DEFAULT_STEP]] * max(1, round((top / frames[c.family]) ** a.family_power))
            print({f: round((top / n) ** a.family_power) for f, n in frames.items()})
            a.prior.write_bytes(pickle.dumps(PosePrior.fit(motions, **kw)))
    if not a.prior.exists():
        with tempfile.TemporaryDirectory() as tmp:
            fit = _fit_priors(data, {"dev": fold.train}, Path(tmp), 1)["dev"]
            a.prior.write_bytes(Path(fit["path"]).read_bytes())
    by_name = {c.name: c for c in data.clips}
    wins = select_windows([c for c in data.clips if c.subject in fold.test], WINDOW_FRAMES, WINDOWS_PER_FAMILY)
    opts = parse_learned_options(a.option)
    points = []
    for w in wins:
        X = by_name[w.clip].positions_world[w.start:w.start + WINDOW_FRAMES]
        for kind in CameraKind:
            points.append(ScenePoint("dev", w.family, w.clip, w.start, kind, X, data.fps, WINDOW_FRAMES, 0,
                                     _seed(0, w.clip, w.start, kind), tuple(a.modes.split(",")), str(a.prior), opts))
    recs = pool_map(run_diag, points, a.jobs)
    a.out.parent.mkdir(parents=True, exist_ok=True)
    a.out.write_text(json.dumps(recs))
    print(summarize(recs))


if __name__ == "__main__":
    main()
