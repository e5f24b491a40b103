"""Procedural, non-repeating textures for the rendered scene.

Feature matching (SIFT in the camera stage) needs texture that is rich at
several scales and never repeats, so that every patch is distinctive. Each
texture is a sum of smooth colour noise at three scales plus a few hundred
random shapes (discs, rectangles, strokes, glyphs) of random colour and size
drawn with OpenCV. It is band-limited (a slight blur) so that minification
by the perspective warp aliases little. Written by hand because no installed
package ships texture images large and varied enough for this.
"""

from __future__ import annotations

import cv2
import numpy as np

_GLYPHS = "ABCDEFGHJKLMNPQRSTUVWXYZ0123456789#&%@"


def _noise(rng: np.random.Generator, shape_hw: tuple[int, int], cell_px: float) -> np.ndarray:
    """(H, W, 3) smooth colour noise in [-1, 1] with features about ``cell_px`` wide."""
    h, w = shape_hw
    gh, gw = max(2, int(np.ceil(h / cell_px)) + 1), max(2, int(np.ceil(w / cell_px)) + 1)
    grid = rng.uniform(-1.0, 1.0, size=(gh, gw, 3)).astype(np.float32)
    return cv2.resize(grid, (w, h), interpolation=cv2.INTER_CUBIC)


def procedural_texture(
    rng: np.random.Generator,
    size_px: tuple[int, int],
    *,
    palette_rgb: np.ndarray | None = None,
    min_feature_px: float = 3.0,
    max_feature_px: float | None = None,
    shapes_per_kpx: float = 3.0,
) -> np.ndarray:
    """A (H, W, 3) uint8 BGR texture, different for every draw of ``rng``.

    Args:
        rng: the generator (all randomness comes from it).
        size_px: (width, height) of the texture in texels.
        palette_rgb: optional (3,) base colour in [0, 255]; random if None.
        min_feature_px: smallest shape, in texels; the blur is a third of it.
        max_feature_px: largest shape radius, texels (default a sixth of the texture).
        shapes_per_kpx: shapes per 1,000 texels.
    """
    w, h = int(size_px[0]), int(size_px[1])
    base = rng.uniform(60, 200, size=3) if palette_rgb is None else np.asarray(palette_rgb, float)
    img = np.empty((h, w, 3), np.float32)
    img[:] = base[::-1]
    scale = max(w, h)
    for cell, amp in ((scale / 3, 45), (scale / 12, 30), (24.0, 18), (6.0, 14)):
        img += amp * _noise(rng, (h, w), cell)
    img = np.clip(img, 0, 255).astype(np.uint8)
    # Shapes: log-uniform sizes, so the texture has structure at every scale.
    n_shapes = int(np.clip(w * h * shapes_per_kpx / 1000, 40, 6000))
    max_r = min(w, h) / 6 if max_feature_px is None else max_feature_px
    max_r = max(min_feature_px * 2, max_r)
    # largest first, so the small shapes that make most of the features stay on top
    log_r = np.sort(rng.uniform(np.log(min_feature_px), np.log(max_r), size=n_shapes))[::-1]
    # every random parameter drawn at once (one generator call per kind of value, not per shape)
    kinds = rng.integers(0, 5, size=n_shapes)
    radii = np.maximum(1, np.round(np.exp(log_r))).astype(int)
    centers = (rng.random((n_shapes, 2)) * [w, h]).astype(int)
    colors = rng.integers(0, 256, size=(n_shapes, 3))
    filled = rng.random(n_shapes) < 0.65
    aspect = rng.uniform(0.2, 1.0, size=(n_shapes, 2))
    angle = rng.uniform(0, 180, size=n_shapes)
    n_vertices = rng.integers(2, 5, size=n_shapes)
    offsets = rng.normal(size=(n_shapes, 4, 2))
    glyphs = rng.integers(0, len(_GLYPHS), size=(n_shapes, 3))
    for i in range(n_shapes):
        c, ri, kind = (int(centers[i, 0]), int(centers[i, 1])), int(radii[i]), kinds[i]
        color = tuple(int(v) for v in colors[i])
        if kind == 0:
            cv2.circle(img, c, ri, color, -1 if filled[i] else max(1, ri // 4), cv2.LINE_AA)
        elif kind == 1:
            p2 = (int(c[0] + aspect[i, 0] * ri), int(c[1] + aspect[i, 1] * ri))
            cv2.rectangle(img, c, p2, color, -1 if filled[i] else max(1, ri // 5), cv2.LINE_AA)
        elif kind == 2:
            pts = (np.asarray(c) + ri * offsets[i, : n_vertices[i]]).astype(np.int32)
            cv2.polylines(img, [pts], bool(filled[i]), color, max(1, ri // 6), cv2.LINE_AA)
        elif kind == 3:
            axes = (ri, max(1, int(ri * aspect[i, 0])))
            cv2.ellipse(img, c, axes, float(angle[i]), 0, 360, color, -1, cv2.LINE_AA)
        else:
            text = "".join(_GLYPHS[g] for g in glyphs[i, : 1 + n_vertices[i] % 3])
            font_scale = max(0.3, ri / 12)
            cv2.putText(img, text, c, cv2.FONT_HERSHEY_SIMPLEX, font_scale, color,
                        max(1, int(font_scale * 1.5)), cv2.LINE_AA)
    sigma = min_feature_px / 3
    if sigma > 0.3:
        img = cv2.GaussianBlur(img, (0, 0), sigma)
    return img
