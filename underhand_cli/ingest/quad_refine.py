"""Sub-pixel refinement of a detected tag quad, and the C library's decision margin.

:func:`refine_quad_edges` refits each edge of OpenCV's coarse quad with a weighted line
through the gradient peaks along its normal and intersects the lines (the "Edge refinement"
section of :mod:`underhand_cli.ingest.apriltag`); :func:`decision_margin` computes the
margin OpenCV does not report.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

__all__ = [
    "decision_margin",
]

FloatArray = npt.NDArray[np.float64]


_STEP_PX = 0.25  # search step along the normal
_GRADIENT_HALF_BASE_PX = 1.0  # intensity difference taken +-1 px around each step
_SECOND_PASS_SEARCH_PX = 1.5


def refine_quad_edges(
    gray_f: npt.NDArray[np.float32],
    corners_cv: FloatArray,
    *,
    search_px: float = 2.5,
    max_shift_px: float = 4.0,
) -> FloatArray | None:
    """Refit a dark-bordered quad's corners to its four edges (module docstring).

    Args:
        gray_f: ``(H, W) float32`` image, grey levels.
        corners_cv: ``(4, 2)`` coarse corners, OpenCV pixels, consecutive around the quad.
        search_px: Half-width of the first search along each edge normal, px.
        max_shift_px: Reject the result if a corner moves further than this, px.

    Returns:
        ``(4, 2) float64`` refined corners (same order and pixel convention), or None when
        the fit failed.
    """
    coarse = np.asarray(corners_cv, dtype=np.float64)
    quad = coarse
    for half_range in (search_px, min(search_px, _SECOND_PASS_SEARCH_PX)):
        fitted = _refit_once(gray_f, quad, half_range)
        if fitted is None:
            return None
        quad = fitted
    if not np.all(np.isfinite(quad)):
        return None
    if np.max(np.linalg.norm(quad - coarse, axis=1)) > max_shift_px or not _is_convex(quad):
        return None
    return quad


def _refit_once(
    gray_f: npt.NDArray[np.float32], quad: FloatArray, half_range: float
) -> FloatArray | None:
    import cv2

    a = quad
    b = np.roll(quad, -1, axis=0)  # edge e runs from corner e to corner e + 1
    length = np.linalg.norm(b - a, axis=1)
    if np.any(length < 4.0):
        return None
    u = (b - a) / length[:, None]
    normal = np.stack([u[:, 1], -u[:, 0]], axis=1)
    outward = np.sign(np.einsum("ij,ij->i", (a + b) / 2 - quad.mean(axis=0), normal))
    normal = normal * np.where(outward == 0, 1.0, outward)[:, None]

    n_samples = int(np.clip(length.min(), 8, 256))
    margin = np.minimum(0.25, (half_range + _GRADIENT_HALF_BASE_PX + 1.0) / length)
    frac = np.linspace(0.0, 1.0, n_samples)
    alpha = margin[:, None] + (1.0 - 2.0 * margin[:, None]) * frac[None, :]  # (4, S)
    points = a[:, None, :] + alpha[..., None] * (b - a)[:, None, :]  # (4, S, 2)
    steps = np.arange(-half_range, half_range + 1e-9, _STEP_PX)  # (T,)
    offsets = np.stack([steps + _GRADIENT_HALF_BASE_PX, steps - _GRADIENT_HALF_BASE_PX])  # (2, T)
    where = (
        points[None, :, :, None, :]
        + offsets[:, None, None, :, None] * normal[None, :, None, None, :]
    )  # (2, 4, S, T, 2)
    flat = where.reshape(-1, steps.size, 2).astype(np.float32)
    values = cv2.remap(
        gray_f, flat[..., 0], flat[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).reshape(2, 4, n_samples, steps.size)
    rise = values[0] - values[1]  # outside (white) minus inside (black)
    weight = np.square(np.maximum(rise, 0.0)).astype(np.float64)  # (4, S, T)
    total = weight.sum(axis=2)  # (4, S)
    with np.errstate(invalid="ignore", divide="ignore"):
        position = (weight * steps).sum(axis=2) / total
    ok = total > 0
    edge_points = points + np.where(ok, position, 0.0)[..., None] * normal[:, None, :]
    fitted = _fit_lines(edge_points, np.where(ok, total, 0.0))
    if fitted is None:
        return None
    mean, direction = fitted
    # Corner i joins edge i - 1 and edge i: solve p0 + l0 d0 = p1 + l1 d1.
    p0, d0 = np.roll(mean, 1, axis=0), np.roll(direction, 1, axis=0)
    p1, d1 = mean, direction
    det = -d0[:, 0] * d1[:, 1] + d0[:, 1] * d1[:, 0]
    if np.any(np.abs(det) < 1e-6):
        return None
    rhs = p1 - p0
    lam = (-rhs[:, 0] * d1[:, 1] + rhs[:, 1] * d1[:, 0]) / det
    return np.asarray(p0 + lam[:, None] * d0, dtype=np.float64)


def _fit_lines(points: FloatArray, weights: FloatArray) -> tuple[FloatArray, FloatArray] | None:
    """Weighted total-least-squares lines through ``(4, S, 2)`` points, one per edge.

    Fitted once, then again without the points more than 3 MAD (at least 0.2 px) from the
    first line. Returns ``(point (4, 2), unit direction (4, 2))`` or None if an edge has fewer
    than 4 usable points.
    """
    w = weights
    mean = direction = np.zeros((4, 2))
    for first in (True, False):
        if np.any(np.count_nonzero(w > 0, axis=1) < 4):
            return None
        total = w.sum(axis=1)
        mean = np.einsum("es,esk->ek", w, points) / total[:, None]
        d = points - mean[:, None, :]
        cxx = np.einsum("es,es->e", w, d[..., 0] ** 2)
        cyy = np.einsum("es,es->e", w, d[..., 1] ** 2)
        cxy = np.einsum("es,es->e", w, d[..., 0] * d[..., 1])
        theta = 0.5 * np.arctan2(2.0 * cxy, cxx - cyy)  # direction of largest spread
        direction = np.stack([np.cos(theta), np.sin(theta)], axis=1)
        if first:
            residual = d[..., 0] * -direction[:, None, 1] + d[..., 1] * direction[:, None, 0]
            r = np.where(w > 0, residual, np.nan)
            median = _row_nanmedian(r)
            mad = _row_nanmedian(np.abs(r - median[:, None]))
            limit = np.maximum(3.0 * 1.4826 * mad, 0.2)
            w = np.where(np.abs(residual - median[:, None]) <= limit[:, None], w, 0.0)
    return mean, direction


def _row_nanmedian(x: FloatArray) -> FloatArray:
    """Median of each row ignoring NaN (every row has a finite entry); faster than
    ``np.nanmedian`` on small arrays."""
    count = np.count_nonzero(~np.isnan(x), axis=1)
    ordered = np.sort(x, axis=1)  # NaN sorts last
    rows = np.arange(x.shape[0])
    return np.asarray(
        0.5 * (ordered[rows, (count - 1) // 2] + ordered[rows, count // 2]), dtype=np.float64
    )


def _is_convex(quad: FloatArray) -> bool:
    d = np.roll(quad, -1, axis=0) - quad
    cross = d[:, 0] * np.roll(d, -1, axis=0)[:, 1] - d[:, 1] * np.roll(d, -1, axis=0)[:, 0]
    return bool(np.all(cross > 0) or np.all(cross < 0))


def decision_margin(
    gray_f: npt.NDArray[np.float32], corners_cv: FloatArray, marker_bits: int
) -> float:
    """The AprilTag C library's decision margin, computed from the image.

    The tag's cells are sampled through the homography of the corners: the black border ring
    gives the black level, the ring of cells just outside it (the white quiet zone) the white
    level, and their mean is the threshold. Each data bit's value is its cell's mean intensity
    (5 samples in the cell's centre half) minus the threshold; as in the C library, the margin
    is the smaller of the mean ``value`` over the bits read as white and the mean ``-value``
    over the bits read as black. Grey levels, 0-255; low (below ~10) means a doubtful read.
    On the AprilTags.jl photo the C library reports 72, 42 and 28 for tags 5, 6 and 9;
    this gives 73, 36 and 20.

    Args:
        gray_f: ``(H, W) float32`` image.
        corners_cv: ``(4, 2)`` corners in OpenCV's order (``c0`` the top-left of OpenCV's
            pattern) and OpenCV pixels.
        marker_bits: Data bits along a side (6 for tag36h11).
    """
    import cv2

    m = int(marker_bits)
    g = m + 2  # data bits plus the black border
    square = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0], [0.0, 1.0]], dtype=np.float32)
    H = cv2.getPerspectiveTransform(square, np.asarray(corners_cv, dtype=np.float32))
    idx = np.arange(g)
    rr, cc = np.meshgrid(idx, idx, indexing="ij")
    data = (rr >= 1) & (rr <= m) & (cc >= 1) & (cc <= m)
    ring = ~data
    jitter = np.array([[0.0, 0.0], [0.25, 0.25], [0.25, -0.25], [-0.25, 0.25], [-0.25, -0.25]])
    centres = np.stack([cc[data], rr[data]], axis=1) + 0.5  # (m*m, 2) in cells
    data_pts = (centres[:, None, :] + jitter[None]) / g
    black_pts = (np.stack([cc[ring], rr[ring]], axis=1) + 0.5) / g
    outer = np.concatenate(
        [
            np.stack([idx + 0.5, np.full(g, -0.5)], axis=1),
            np.stack([idx + 0.5, np.full(g, g + 0.5)], axis=1),
            np.stack([np.full(g, -0.5), idx + 0.5], axis=1),
            np.stack([np.full(g, g + 0.5), idx + 0.5], axis=1),
        ]
    )
    white_pts = outer / g
    all_pts = np.concatenate([data_pts.reshape(-1, 2), black_pts, white_pts]).astype(np.float32)
    img_pts = cv2.perspectiveTransform(all_pts[None], H)[0]
    values = cv2.remap(
        gray_f,
        img_pts[:, 0:1].copy(),
        img_pts[:, 1:2].copy(),
        cv2.INTER_LINEAR,
        borderMode=cv2.BORDER_REPLICATE,
    ).reshape(-1)
    n_data = data_pts.shape[0] * data_pts.shape[1]
    cell_values = values[:n_data].reshape(-1, len(jitter)).mean(axis=1)
    black = float(np.median(values[n_data : n_data + len(black_pts)]))
    white = float(np.median(values[n_data + len(black_pts) :]))
    v = cell_values - 0.5 * (black + white)
    white_read, black_read = v[v > 0], -v[v <= 0]
    margins = [float(x.mean()) for x in (white_read, black_read) if x.size]
    return min(margins) if margins else 0.0
