"""Ray-sphere candidates (Park & Sheikh 2011, eq. 8-9).

In frame t the limb endpoint lies on the ray ``C_t + s v_t`` through its
keypoint and on the sphere of radius r around the parent ``P_t``:
``s = v.(P - C) +- sqrt((v.(P - C))^2 - |P - C|^2 + r^2)`` (eq. 9). Written
relative to the parent, the two candidates are ``m_t +- l_t v_t`` where
``m_t`` is the foot of the perpendicular from the parent to the ray (so
``m_t . v_t = 0``) and ``l_t = sqrt(discriminant)``.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np


class MissPolicy(StrEnum):
    """What to do where noise makes the ray miss the sphere."""

    TANGENT = "tangent"  # take the point of the ray closest to the parent (l = 0)
    RADIUS = "radius"  # grow the radius until the ray touches (section 5.1); same point, recorded as a radius change


@dataclass(frozen=True)
class Candidates:
    """Both intersections of every frame, relative to the parent.

    Attributes:
        mid: (F, 3) foot of the perpendicular from the parent to the ray, m_t.
        ray: (F, 3) unit ray directions v_t (camera to point).
        half: (F,) half chord length l_t >= 0; candidates are mid +- half * ray.
        observed: (F,) bool, frames with a keypoint and a parent.
        missed: (F,) bool, observed frames where the ray missed the sphere.
        radius_needed: (F,) distance from the parent to the ray (NaN unobserved).
    """

    mid: np.ndarray
    ray: np.ndarray
    half: np.ndarray
    observed: np.ndarray
    missed: np.ndarray
    radius_needed: np.ndarray

    def points(self, sign: np.ndarray) -> np.ndarray:
        """(F, 3) relative vectors of the candidates picked by sign (F,) in {-1, +1}."""
        return self.mid + (np.asarray(sign, float) * self.half)[:, None] * self.ray

    @property
    def n_frames(self) -> int:
        return len(self.half)


def ray_sphere_candidates(
    centers_world: np.ndarray,
    rays_world: np.ndarray,
    parent_world: np.ndarray,
    radius_m: float | np.ndarray,
) -> Candidates:
    """Candidates of eq. 9 for one limb.

    Args:
        centers_world: (F, 3) camera centres C_t.
        rays_world: (F, 3) unit directions v_t (NaN where no keypoint).
        parent_world: (F, 3) parent joint P_t (NaN where unknown).
        radius_m: bone length r, scalar or (F,).

    Rays that miss the sphere get l_t = 0 (the tangent point of the grown
    sphere, which is also where the section 5.1 radius adjustment lands).
    """
    C = np.asarray(centers_world, float)
    v = np.asarray(rays_world, float)
    P = np.asarray(parent_world, float)
    r = np.broadcast_to(np.asarray(radius_m, float), (len(C),))
    observed = np.all(np.isfinite(v), axis=1) & np.all(np.isfinite(P), axis=1) & np.all(np.isfinite(C), axis=1)
    PC = P - C
    along = np.einsum("fi,fi->f", v, PC)
    mid = C + along[:, None] * v - P  # foot of the perpendicular, relative to the parent
    d2 = np.einsum("fi,fi->f", mid, mid)
    disc = r**2 - d2
    missed = observed & (disc < 0)
    half = np.sqrt(np.clip(disc, 0.0, None))
    mid[~observed] = np.nan
    half[~observed] = np.nan
    dist = np.sqrt(d2)
    dist[~observed] = np.nan
    return Candidates(mid, v, half, observed, missed, dist)
