"""A pose-conditioned prior on bone directions, learned from motion capture.

Joint-angle limits written by hand say little about which of two mirror
candidates a person is more likely in; a density over the directions real
people's bones take does. Following the idea of pose-conditioned joint-angle
limits (Akhter & Black, CVPR 2015), the direction of a limb's lower bone is
modelled *given* the direction of its upper bone:

- upper bones (upper arm, thigh, and the head point from the neck): the
  density ``p(u)`` of the bone's unit direction ``u`` in the torso's frame
  (:func:`artraj.core.priors.body_frames`: x to the subject's left, y up the
  spine, z forward);
- lower bones (forearm, shank): ``p(v | u)``, the density of the lower bone's
  direction ``v`` in the same frame given the upper bone's ``u``, times
  ``p(v | up) / p(v)`` where the up is known (gravity again, combined as if
  independent of the upper bone given ``v``); where ``u`` was rarely seen,
  ``p(v | u)`` leans on the density of ``v`` relative to ``u`` (in ``u``'s
  swing frame: the joint's flexion, whatever way ``u`` points);
- the torso itself: the density of the world's up in the torso's frame (how
  people lean, bend and lie), for the root stage's choice of the torso's tilt.

Both are tables over directions: kernel density estimates with a von
Mises-Fisher kernel, evaluated on a Fibonacci lattice of the sphere (for
``v``) and of the parent's sphere (for ``u``), looked up at the nearest
lattice point. Right limbs are left limbs mirrored (x -> -x), so both sides
share one table and twice the data. A floor (a share of the uniform density)
keeps every direction possible.

Evaluated per candidate, ``-log p`` is a cost per frame and candidate, so it
stays linear in the binary variables of the branch program, which remains
exact. :mod:`artraj.core.priors` turns it into the program's cost.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

FORMAT = "artraj.pose_prior/1"

#: the bones of the prior: child joint -> (table name, parent joint of the bone, is the bone's child
#: on the right side, the upper bone's child joint for a lower bone)
BONES: dict[str, tuple[str, str, bool, str | None]] = {
    "head": ("head", "neck", False, None),
    "l_elbow": ("upper_arm", "l_shoulder", False, None),
    "r_elbow": ("upper_arm", "r_shoulder", True, None),
    "l_knee": ("thigh", "l_hip", False, None),
    "r_knee": ("thigh", "r_hip", True, None),
    "l_wrist": ("forearm", "l_elbow", False, "l_elbow"),
    "r_wrist": ("forearm", "r_elbow", True, "r_elbow"),
    "l_ankle": ("shank", "l_knee", False, "l_knee"),
    "r_ankle": ("shank", "r_knee", True, "r_knee"),
}
UPPER = ("head", "upper_arm", "thigh")
LOWER = {"forearm": "upper_arm", "shank": "thigh"}
#: the upper bones' contralateral partner (issue 19): an upper arm's direction given the other upper
#: arm's, a thigh's given the other thigh's (both mirrored to the left side)
PARTNER = {"l_elbow": "r_elbow", "r_elbow": "l_elbow", "l_knee": "r_knee", "r_knee": "l_knee"}
#: the pair tables :meth:`PosePrior.fit` builds by default: the upper arms only (the thighs' table
#: made the development subjects worse, docs/prior.md)
PAIRED = ("upper_arm",)


#: kernel mass of a lower bone's fallback (its density relative to the upper bone) in each conditional
#: table of :meth:`PosePrior.fit`; a sample at a lattice point adds about ``n_grid / (2 kappa)`` (12.5
#: at the defaults), so the fallback weighs as much as some 160 samples there (docs/prior.md)
LOWER_SAMPLES = 2000.0


#: the world's up when none is given: +Y
Y_UP = np.array([0.0, 1.0, 0.0])


def fibonacci_sphere(n: int) -> np.ndarray:
    """(n, 3) nearly uniform unit vectors (the Fibonacci lattice)."""
    i = np.arange(n) + 0.5
    z = 1.0 - 2.0 * i / n
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (3.0 - np.sqrt(5.0)) * i
    return np.stack([r * np.cos(phi), z, r * np.sin(phi)], axis=1)


def _vmf(grid: np.ndarray, x: np.ndarray, kappa: float) -> np.ndarray:
    """(G, S) von Mises-Fisher kernel values exp(kappa (g . x - 1)), peak 1."""
    return np.exp(kappa * (grid @ x.T - 1.0))


def nearest(grid: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(N,) index of the lattice point nearest each unit vector of ``x`` (N, 3); -1 where x is not finite."""
    ok = np.isfinite(x).all(axis=1)
    out = np.full(len(x), -1)
    if ok.any():
        out[ok] = np.argmax(x[ok] @ grid.T, axis=1)
    return out


def bone_directions(positions: np.ndarray, joints: tuple[str, ...],
                    up_world: np.ndarray = Y_UP) -> dict[str, np.ndarray]:
    """Unit bone directions in the torso frame, right limbs mirrored to the left.

    Args:
        positions: (F, J, 3) joint positions (any units), world axes with ``up_world`` up.
        joints: the J joint names.
    Returns:
        child joint of each bone in :data:`BONES` -> (F, 3) unit vectors (NaN where unseen),
        and ``"up"`` -> (F, 3) the world's up in the torso frame.
    """
    from .priors import body_frames

    idx = {j: i for i, j in enumerate(joints)}
    pos = {j: positions[:, idx[j]] for j in idx}
    body = body_frames(pos)
    out = {}
    for child, (_, parent, right, _) in BONES.items():
        d = np.einsum("fij,fj->fi", body, pos[child] - pos[parent])
        d = d / np.linalg.norm(d, axis=1, keepdims=True)
        if right:
            d = d * np.array([-1.0, 1.0, 1.0])
        out[child] = d
    out["up"] = body @ np.asarray(up_world, dtype=float)
    return out


@dataclass(frozen=True)
class PosePrior:
    """Learned bone-direction densities; see the module docstring.

    Attributes:
        grid: (N, 3) lattice of the bone directions.
        parent_grid: (M, 3) lattice of the upper bone's direction for the lower bones' tables.
        up_grid: (G, 3) lattice of the world's up in the torso frame, for the upper bones' tables.
        log_upper: table name -> (G, N) log density (per steradian) of an upper bone's direction
            given the up direction's lattice point (gravity: a hanging arm hangs down the world,
            not down the spine, when the torso bends), and at row G its density whatever the up.
        log_lower: table name -> (M, N) log density of a lower bone's direction given the upper
            bone's lattice point.
        log_torso_up: (N,) log density of the world's up in the torso frame, on ``grid``, left and
            right pooled (None in a file built before it was added).
        log_pair: table name (``"upper_arm"``, ``"thigh"``) -> (M + 1, N) log density of an upper
            bone's direction given its contralateral partner's on ``parent_grid`` (both mirrored to
            the left), its marginal at row M (None in a file built before it was added).
        settings: the kernel widths, the floor and the lattice sizes it was built with.
        source: what it was trained on (clip names, counts), recorded for the user.
    """

    grid: np.ndarray
    parent_grid: np.ndarray
    up_grid: np.ndarray
    log_upper: dict[str, np.ndarray]
    log_lower: dict[str, np.ndarray]
    settings: dict = field(default_factory=dict)
    source: dict = field(default_factory=dict)
    log_torso_up: np.ndarray | None = None
    log_pair: dict[str, np.ndarray] | None = None

    # --- fitting -----------------------------------------------------------

    @classmethod
    def fit(cls, motions: list[np.ndarray], joints: tuple[str, ...] | None = None, *, n_grid: int = 1000,
            n_parent: int = 300, n_up: int = 200, kappa: float = 40.0, kappa_parent: float = 25.0,
            kappa_up: float = 25.0, floor: float = 0.01, prior_samples: float = 5.0,
            lower_up: bool = True, pairs: tuple[str, ...] = PAIRED, lower_fallback: str = "swing",
            lower_samples: float | None = LOWER_SAMPLES, source: dict | None = None) -> PosePrior:
        """Fit the tables to motion capture.

        Args:
            motions: (F, J, 3) joint positions per clip, Y up (frames at any rate;
                near-duplicate frames only weigh more).
            joints: the J names (default artraj15's order).
            n_grid, n_parent, n_up: lattice sizes (bone directions; the lower bones'
                conditioning; the upper bones' conditioning on the up direction).
            kappa, kappa_parent, kappa_up: von Mises-Fisher concentrations of the kernels
                (1/kappa is about the kernel's variance in rad^2).
            floor: share of the uniform density mixed in, so no direction is impossible.
            prior_samples: kernel mass of the marginal added to each conditional of the tables given
                the up and given the partner, so that a conditioning direction seen rarely does not
                decide alone (the lower bones' tables: ``lower_samples``).
            lower_up: also tabulate the lower bones given the up (``log_upper["forearm_given_up"]``,
                ``["shank_given_up"]``), combined with the table given the upper bone as if the two
                were independent given the lower bone: ``p(v|u) p(v|up) / p(v)``.
            pairs: the upper bones (``"upper_arm"``, ``"thigh"``) also tabulated given their
                contralateral partner (``log_pair``); empty: none.
            lower_fallback: what a lower bone's conditional falls back on where its upper bone was
                rarely seen: ``"marginal"``, the lower bone's density in the torso frame whatever the
                upper bone; ``"swing"``, its density relative to the upper bone (in the upper bone's
                swing frame, :func:`swing_frames`: a knee's flexion whatever way the thigh points).
            lower_samples: kernel mass of that fallback in each conditional (default ``prior_samples``).
        """
        from .skeleton import JOINTS

        joints = tuple(joints or JOINTS)
        dirs: dict[str, list[np.ndarray]] = {}
        for X in motions:
            for child, d in bone_directions(np.asarray(X, dtype=float), joints).items():
                dirs.setdefault(child, []).append(d)
        stacked = {c: np.concatenate(v) for c, v in dirs.items()}
        grid, pgrid, ugrid = fibonacci_sphere(n_grid), fibonacci_sphere(n_parent), fibonacci_sphere(n_up)
        uniform = 1.0 / (4 * np.pi)
        cell = 4 * np.pi / n_grid

        def density(counts: np.ndarray) -> np.ndarray:  # (..., N) kernel sums -> log density per sr
            total = counts.sum(axis=-1, keepdims=True)
            p = np.where(total > 0, counts / np.maximum(total, 1e-300) / cell, uniform)
            return np.log((1 - floor) * p + floor * uniform)

        log_upper, log_lower = {}, {}
        for name in UPPER:
            x = np.concatenate([stacked[c] for c, b in BONES.items() if b[0] == name])
            up = np.concatenate([stacked["up"] * (np.array([-1.0, 1.0, 1.0]) if b[2] else 1.0)
                                 for c, b in BONES.items() if b[0] == name])
            ok = np.isfinite(x).all(axis=1) & np.isfinite(up).all(axis=1)
            joint_counts = _chunked_joint_sum(ugrid, up[ok], kappa_up, grid, x[ok], kappa)
            marginal = _chunked_kernel_sum(grid, x[ok], kappa)
            conditional = joint_counts + prior_samples * (marginal / marginal.sum())[None, :]
            log_upper[name] = density(np.vstack([conditional, marginal[None, :]]))
        for name in LOWER:
            u, v = [], []
            for c, b in BONES.items():
                if b[0] == name:
                    u.append(stacked[b[3]])
                    v.append(stacked[c])
            u, v = np.concatenate(u), np.concatenate(v)
            ok = np.isfinite(u).all(axis=1) & np.isfinite(v).all(axis=1)
            joint_counts = _chunked_joint_sum(pgrid, u[ok], kappa_parent, grid, v[ok], kappa)
            # where the upper bone was rarely seen, the conditional falls back on the lower bone's marginal,
            # or on its density relative to the upper bone (the joint's flexion, which generalises over
            # upper-bone directions the corpus rarely holds)
            if lower_fallback == "swing":
                fallback = _swing_fallback(pgrid, grid, u[ok], v[ok], kappa)
            elif lower_fallback == "marginal":
                fallback = joint_counts.sum(axis=0)[None, :]
            else:
                raise ValueError(f"lower_fallback={lower_fallback!r} but expected 'marginal' or 'swing'")
            fallback = fallback / fallback.sum(axis=1, keepdims=True)
            mass = prior_samples if lower_samples is None else lower_samples
            log_lower[name] = density(joint_counts + mass * fallback)
            if lower_up:  # the lower bone given the up as well, combined as if independent given the bone
                up = np.concatenate([stacked["up"] * (np.array([-1.0, 1.0, 1.0]) if b[2] else 1.0)
                                     for c, b in BONES.items() if b[0] == name])
                okk = ok & np.isfinite(up).all(axis=1)
                cu = _chunked_joint_sum(ugrid, up[okk], kappa_up, grid, v[okk], kappa)
                m2 = cu.sum(axis=0)
                log_upper[name + "_given_up"] = density(np.vstack([cu + prior_samples * (m2 / m2.sum())[None, :],
                                                                   m2[None, :]]))
        # the torso's tilt: the up in the torso frame, with its mirror image (a subject leaning left is as
        # likely as one leaning right), kernel as wide as the up's conditioning
        up = stacked["up"][np.isfinite(stacked["up"]).all(axis=1)]
        up = np.concatenate([up, up * np.array([-1.0, 1.0, 1.0])])
        log_torso_up = density(_chunked_kernel_sum(grid, up, kappa_up))
        # an upper arm (thigh) given the other one, both mirrored to the left; both orders pooled, so the
        # table serves whichever side is solved second (mirroring the body swaps the two roles)
        log_pair = None
        if pairs:
            log_pair = {}
            for name in pairs:
                a, b = (stacked[c] for c, bone in BONES.items() if bone[0] == name)
                cond, target = np.concatenate([a, b]), np.concatenate([b, a])
                ok = np.isfinite(cond).all(axis=1) & np.isfinite(target).all(axis=1)
                joint_counts = _chunked_joint_sum(pgrid, cond[ok], kappa_parent, grid, target[ok], kappa)
                marginal = joint_counts.sum(axis=0)
                log_pair[name] = density(np.vstack([joint_counts + prior_samples * (marginal / marginal.sum())[None, :],
                                                    marginal[None, :]]))
        settings = dict(n_grid=n_grid, n_parent=n_parent, n_up=n_up, kappa=kappa, kappa_parent=kappa_parent,
                        kappa_up=kappa_up, floor=floor, prior_samples=prior_samples, lower_up=lower_up,
                        lower_fallback=lower_fallback, samples=int(sum(len(X) for X in motions)))
        if lower_samples is not None:
            settings["lower_samples"] = lower_samples
        if pairs:
            settings["pairs"] = list(pairs)
        return cls(grid, pgrid, ugrid, log_upper, log_lower, settings, dict(source or {}), log_torso_up, log_pair)

    # --- evaluation --------------------------------------------------------

    def nll(self, joint: str, bone_body: np.ndarray, parent_bone_body: np.ndarray | None = None,
            up_body: np.ndarray | None = None) -> np.ndarray:
        """(F,) -log density of the bone ending at ``joint``, directions in the torso frame.

        Args:
            joint: the bone's child joint (a key of :data:`BONES`).
            bone_body: (F, 3) the bone's direction (any length) in the torso frame, unmirrored.
            parent_bone_body: (F, 3) the upper bone's direction, for a forearm or shank.
            up_body: (F, 3) the world's up in the torso frame, for an upper bone; None (or NaN
                in a frame) when unknown: the density whatever the up.
        Returns:
            NaN where a direction is not finite.
        """
        name, _, right, upper = BONES[joint]
        flip = np.array([-1.0, 1.0, 1.0]) if right else np.ones(3)
        v = _unit(bone_body) * flip
        i = nearest(self.grid, v)
        if upper is None:
            g = np.full(len(v), len(self.up_grid))  # the last row: whatever the up
            if up_body is not None:
                gi = nearest(self.up_grid, _unit(np.broadcast_to(up_body, v.shape)) * flip)
                g = np.where(gi < 0, g, gi)
            out = -self.log_upper[name][g, np.maximum(i, 0)]
        else:
            if parent_bone_body is None:
                raise ValueError(f"{joint}: the prior of a lower bone needs the upper bone's direction")
            m = nearest(self.parent_grid, _unit(parent_bone_body) * flip)
            out = -self.log_lower[name][np.maximum(m, 0), np.maximum(i, 0)]
            extra = self.log_upper.get(name + "_given_up")
            if extra is not None and up_body is not None:
                gi = nearest(self.up_grid, _unit(np.broadcast_to(up_body, v.shape)) * flip)
                ok = gi >= 0
                out = out - np.where(ok, extra[np.maximum(gi, 0), np.maximum(i, 0)] - extra[-1, np.maximum(i, 0)], 0.0)
            i = np.where(m < 0, -1, i)
        return np.where(i < 0, np.nan, out)

    def has_pair(self, joint: str) -> bool:
        """Whether the prior holds a pair table for the bone ending at ``joint``."""
        return bool(self.log_pair) and joint in PARTNER and BONES[joint][0] in self.log_pair

    def nll_pair(self, joint: str, bone_body: np.ndarray, partner_body: np.ndarray) -> np.ndarray:
        """(F,) ``-log p(v | w) + log p(v)`` of an upper arm's (a thigh's) direction ``v`` given its
        contralateral partner's ``w`` (:data:`PARTNER`), both (F, 3) in the torso frame, unmirrored:
        what the partner adds to the bone's own prior (negative where it makes ``v`` likelier). NaN
        where either is not finite. ValueError if the prior has no such table."""
        name, _, right, _ = BONES[joint]
        if not self.log_pair or name not in self.log_pair:
            raise ValueError(f"this prior has no {name} pair table (rebuild it with `artraj prior build`)")
        flip = np.array([-1.0, 1.0, 1.0])
        v = _unit(bone_body) * (flip if right else 1.0)
        w = _unit(np.broadcast_to(partner_body, v.shape)) * (1.0 if right else flip)
        i, m = nearest(self.grid, v), nearest(self.parent_grid, w)
        table = self.log_pair[name]
        out = table[-1, np.maximum(i, 0)] - table[np.maximum(m, 0), np.maximum(i, 0)]
        return np.where((i < 0) | (m < 0), np.nan, out)

    def nll_torso_up(self, up_body: np.ndarray) -> np.ndarray:
        """(F,) -log density of the world's up ``up_body`` (F, 3) in the torso frame, above the table's
        least value (0 for the most common tilt); NaN where not finite. ValueError if the prior has no
        torso table (a file built before it was added)."""
        if self.log_torso_up is None:
            raise ValueError("this prior has no torso table (rebuild it with `artraj prior build`)")
        i = nearest(self.grid, _unit(np.atleast_2d(up_body)))
        out = self.log_torso_up.max() - self.log_torso_up[np.maximum(i, 0)]
        return np.where(i < 0, np.nan, out)

    def torso_up_smooth(self, kappa: float = 150.0):
        """A smooth version of :meth:`nll_torso_up` for gradient-based fitting: a function (F, 3) -> (F,).

        The lattice's nearest-point lookup is a step function, which a least-squares solver cannot
        follow; this smooths the table with a von Mises-Fisher kernel (``kappa``: about 5 degrees),
        tabulates it every 2 degrees in polar angle from the torso's y and azimuth about it, and
        interpolates linearly. Built once per prior.
        """
        cached = getattr(self, "_torso_up_smooth", None)
        if cached is not None and cached[0] == kappa:
            return cached[1]
        from scipy.interpolate import RegularGridInterpolator

        if self.log_torso_up is None:
            raise ValueError("this prior has no torso table (rebuild it with `artraj prior build`)")
        theta = np.radians(np.arange(0.0, 180.1, 2.0))
        phi = np.radians(np.arange(-180.0, 180.1, 2.0))
        T, P = np.meshgrid(theta, phi, indexing="ij")
        d = np.stack([np.sin(T) * np.sin(P), np.cos(T), np.sin(T) * np.cos(P)], axis=-1).reshape(-1, 3)
        density = np.exp(self.log_torso_up)
        p = np.empty(len(d))
        for a in range(0, len(d), 2000):  # chunks bound the kernel matrix to about 16 MB
            w = np.exp(kappa * (d[a:a + 2000] @ self.grid.T - 1.0))
            p[a:a + 2000] = (w @ density) / w.sum(axis=1)
        nll = -np.log(p)
        table = (nll - nll.min()).reshape(T.shape)
        interp = RegularGridInterpolator((theta, phi), table, bounds_error=False, fill_value=None)

        def f(up_body: np.ndarray) -> np.ndarray:
            u = _unit(np.atleast_2d(up_body))
            th = np.arccos(np.clip(u[:, 1], -1.0, 1.0))
            ph = np.arctan2(u[:, 0], u[:, 2])
            return interp(np.stack([th, ph], axis=-1))

        object.__setattr__(self, "_torso_up_smooth", (kappa, f))
        return f

    def nll_floor(self, joint: str) -> float:
        """The smallest -log density the bone's table holds (its most likely direction)."""
        name, _, _, upper = BONES[joint]
        table = self.log_upper[name] if upper is None else self.log_lower[name]
        return float(-table.max())

    # --- as arrays (the file format lives in artraj.pipeline.prior) ---------------

    def to_arrays(self) -> tuple[dict, dict[str, np.ndarray]]:
        """(header, arrays) that :meth:`from_arrays` turns back into this prior."""
        header = {"format": FORMAT, "settings": self.settings, "source": self.source,
                  "upper": list(self.log_upper), "lower": list(self.log_lower),
                  "torso_up": self.log_torso_up is not None, **({"pair": list(self.log_pair)} if self.log_pair else {})}
        arrays = {"grid": self.grid, "parent_grid": self.parent_grid, "up_grid": self.up_grid,
                  **{f"upper_{k}": v.astype(np.float16) for k, v in self.log_upper.items()},
                  **{f"lower_{k}": v.astype(np.float16) for k, v in self.log_lower.items()}}
        if self.log_torso_up is not None:
            arrays["torso_up"] = self.log_torso_up.astype(np.float16)
        for k, v in (self.log_pair or {}).items():
            arrays[f"pair_{k}"] = v.astype(np.float16)
        return header, arrays

    @classmethod
    def from_arrays(cls, header: dict, arrays) -> PosePrior:
        """The prior of :meth:`to_arrays`' output; ValueError saying what is wrong otherwise."""
        if header.get("format") != FORMAT:
            raise ValueError(f"format {header.get('format')!r}, expected {FORMAT!r}")
        try:
            grid, pgrid, ugrid = (np.asarray(arrays[k], dtype=float) for k in ("grid", "parent_grid", "up_grid"))
            upper = {k: np.asarray(arrays[f"upper_{k}"], dtype=float) for k in header["upper"]}
            lower = {k: np.asarray(arrays[f"lower_{k}"], dtype=float) for k in header["lower"]}
            torso_up = np.asarray(arrays["torso_up"], dtype=float) if header.get("torso_up") else None
            pair = {k: np.asarray(arrays[f"pair_{k}"], dtype=float) for k in header.get("pair", [])} or None
        except KeyError as e:
            raise ValueError(f"array {e} missing") from None
        missing = [k for k in UPPER if k not in upper] + [k for k in LOWER if k not in lower]
        if missing:
            raise ValueError(f"tables {missing} missing")
        for g in (grid, pgrid, ugrid):
            if g.ndim != 2 or g.shape[1] != 3 or not np.isfinite(g).all():
                raise ValueError(f"a lattice of shape {g.shape}, expected (n, 3) finite")
        if any(t.shape != (len(ugrid) + 1, len(grid)) for t in upper.values()) or \
                any(t.shape != (len(pgrid), len(grid)) for t in lower.values()):
            raise ValueError("table shapes do not match the lattices")
        if pair is not None and any(t.shape != (len(pgrid) + 1, len(grid)) for t in pair.values()):
            raise ValueError("pair table shapes do not match the lattices")
        if torso_up is not None and torso_up.shape != (len(grid),):
            raise ValueError(f"torso table of shape {torso_up.shape}, expected ({len(grid)},)")
        if not all(np.isfinite(t).all() for t in [*upper.values(), *lower.values(), *(pair or {}).values(),
                                                   *([] if torso_up is None else [torso_up])]):
            raise ValueError("a table holds non-finite values")
        return cls(grid, pgrid, ugrid, upper, lower, dict(header.get("settings", {})),
                   dict(header.get("source", {})), torso_up, pair)


def _unit(x: np.ndarray) -> np.ndarray:
    n = np.linalg.norm(x, axis=-1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        return x / n


def swing_frames(u: np.ndarray, rest: np.ndarray = -Y_UP) -> np.ndarray:
    """(n, 3, 3) rotations taking ``rest`` (the bone hanging down the spine) to each unit ``u`` (n, 3)
    about the axis ``rest x u`` (the swing without twist): the upper bone's own frame, whose
    columns are where the torso frame's axes go. Near ``u = -rest`` (a bone straight up) the axis is
    ill-defined; there the rotation about the torso's x is used."""
    u = _unit(np.asarray(u, dtype=float))
    a = np.cross(rest, u)
    c = u @ rest
    K = np.zeros((len(u), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = a[:, 2], -a[:, 1], a[:, 0]
    R = np.eye(3)[None] + K + (K @ K) / np.maximum(1.0 + c, 1e-6)[:, None, None]
    flip = 1.0 + c < 1e-6  # straight up: half a turn about x
    R[flip] = np.diag([1.0, -1.0, -1.0])
    return R


#: lattice of the relative direction in :func:`_swing_fallback`: fine, since it is looked up rotated
_SWING_GRID = 4000


def _swing_fallback(pgrid: np.ndarray, grid: np.ndarray, u: np.ndarray, v: np.ndarray, kappa: float) -> np.ndarray:
    """(M, N) kernel density of the lower bone relative to its upper bone, ``R(u)^T v``
    (:func:`swing_frames`), expressed in the torso frame for each upper-bone lattice point ``m``:
    its value at ``R(pgrid[m])^T grid[n]``."""
    rel = np.einsum("nji,nj->ni", swing_frames(u), v)
    fine = fibonacci_sphere(_SWING_GRID)
    dens = _chunked_kernel_sum(fine, rel, kappa)
    Rm = swing_frames(pgrid)
    out = np.empty((len(pgrid), len(grid)))
    for m in range(len(pgrid)):
        out[m] = dens[nearest(fine, grid @ Rm[m])]
    return out


#: samples per chunk of the kernel sums: bounds the (grid x chunk) kernel matrices to about 100 MB
_CHUNK = 10_000


def _chunked_kernel_sum(grid: np.ndarray, x: np.ndarray, kappa: float) -> np.ndarray:
    """(G,) sum over samples of the kernel at each lattice point."""
    out = np.zeros(len(grid))
    for a in range(0, len(x), _CHUNK):
        out += _vmf(grid, x[a:a + _CHUNK], kappa).sum(axis=1)
    return out


def _chunked_joint_sum(pgrid: np.ndarray, u: np.ndarray, kappa_u: float, grid: np.ndarray, v: np.ndarray,
                       kappa_v: float) -> np.ndarray:
    """(M, N) sum over samples of K(parent point, u) K(point, v)."""
    out = np.zeros((len(pgrid), len(grid)))
    for a in range(0, len(u), _CHUNK):
        out += _vmf(pgrid, u[a:a + _CHUNK], kappa_u) @ _vmf(grid, v[a:a + _CHUNK], kappa_v).T
    return out
