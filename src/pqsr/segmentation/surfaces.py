"""Objects of an organised cloud (a depth image), parted where their surfaces fold inwards.

A range camera's cloud is an image: each pixel's neighbours are its neighbours on the
surface, found without a k-d tree. :func:`grid_segments` uses that grid in the steps below,
all of them whole-array numpy operations, on each group of the pixels over the table that lie
within reach of one another (:func:`_regions`: the box of each group, not the whole crop,
whose table between the objects no step needs):

1. **Normals** (:func:`grid_surface`): the covariance of the points in a
   ``(2 radius + 1)``-pixel square window (box sums of the coordinates and their
   products, as integral-image normal estimation takes them), its least eigenvector turned towards
   the sensor, and its centroid, which the steps below read. A window of pixels spans more
   of the surface the farther it is, as the noise it must average grows.
2. **Folds** (:func:`fold_pixels`): a pixel lies on a fold when the normals ``step`` pixels
   to either side of it (along rows, columns or a diagonal), on the same surface, meet
   *concavely* at more than ``concave_angle`` — ``(n_a - n_b) . (x_a - x_b) < 0``, the
   convexity test of locally convex connected patches (LCCP) — or turn by more than
   ``sharp_angle`` (a rim: the inside and the outside of a bowl's wall). Where one box
   stands on another, or a pot on a tin, or a handle meets its pot, the surfaces fold
   inwards; the edges of one box fold outwards and stay joined. The normals are taken
   ``step`` pixels away, beyond their own window, so a fold is seen at its full angle
   rather than blurred by the window. A pixel also lies on a fold where the surface
   *steps* without turning (:func:`fold_pixels`' ``step_offset``): the centroids of the
   windows to either side lie farther apart along the normals' bisector than ``step_noise``
   standard deviations of the depth noise expected at the pixel's range, while the normals
   agree within ``step_angle``, as the fronts of two boxes side by side, one a little behind
   the other, that no depth jump parts. One flat or evenly curved surface keeps its
   centroids' chord square to the bisector; print and colour change nothing.
3. **Patches**: pixels off the folds are joined to their 8 neighbours closer than the
   depth-scaled step ``step_limit`` (:func:`step_limit`), so depth jumps between an object
   and the one behind it part them; connected components are the patches, and patches of
   fewer than ``min_patch`` pixels are dropped to be regrown.
4. **Regrowing**: pixels on folds and of dropped patches take the label of a labelled
   neighbour, one pixel ring at a time, so each part gets its folds' pixels back.
5. **Objects** (:func:`_objects_of_parts`): parts whose border is mostly not an inward fold
   (a rim: a bowl's inside and outside) are one object; across a fold, a part of less than
   ``attach_fraction`` of a neighbour's pixels and of its colour is attached to the one
   neighbour it shares most border with (a handle, a monitor's neck), so it never bridges
   two objects; the same rule then runs between the objects so made until none attaches (a
   monitor's base borders only its neck, smaller than the base, and joins the monitor once
   the neck has, whatever its shade: a part that borders no larger part is exempt from the
   colour test, which is there for a small object against a larger one); parts of similar
   size, or of other colours, folded against each other are separate objects (a box on a
   box, a pot on a tin).

The thresholds were chosen on the 45 labelled Kinect clouds of the Object Segmentation
Database's learn set as a whole (``benchmarks/bench_segmentation.py``), and the score holds
over a range around each of them rather than at one point; see the README.
"""

from __future__ import annotations

from typing import cast

import numpy as np
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from .compiled_folds import FOLD_TESTS
from .compiled_graph import COMPONENTS, EDGES, REGROWING
from .compiled_moments import WINDOW_SUMS
from .compiled_normals import CUBIC_TERMS, LEAST_VECTORS
from .masks import square_dilation

NEIGHBOURS = ((0, 1), (1, 0), (1, 1), (1, -1))
"""Pixel offsets (rows, columns) of the 8-neighbourhood, each pair once."""


def expected_depth_noise(distance: np.ndarray) -> np.ndarray:
    """Standard deviation of a structured-light depth camera's depth, metres, at range
    ``distance`` (metres): the axial noise model of Nguyen, Izadi and Lovell (2012) for the
    Kinect, ``0.0012 + 0.0019 (d - 0.4)^2``; it grows with the square of the range."""
    distance = np.asarray(distance, dtype=float)
    return np.asarray(0.0012 + 0.0019 * (distance - 0.4) ** 2)


NOISE_SCALES = (0.25, 1.0)
"""The range of :func:`depth_noise_scale`: never noisier than the Kinect model (a table
that is not flat, or a plane a little off, widens the spread without the sensor being worse),
and no less than a quarter of it (a noiseless synthetic cloud leaves the thresholds to their
floors)."""


def depth_noise_scale(heights: np.ndarray, distance: np.ndarray) -> float:
    """How noisy this sensor is against :func:`expected_depth_noise`, measured on its table.

    The table's points lie at height 0 but for the depth noise, so their heights divided by
    the noise the model expects at their range spread as a unit normal would for a sensor as
    noisy as the model. The spread is taken robustly (1.4826 times the median absolute
    deviation: the feet of objects and a few flying pixels in the band do not move it) and
    clipped to :data:`NOISE_SCALES`; with fewer than 100 points it is 1, the model itself.
    A Kinect V2 is quieter than the model, a Kinect v1 about as noisy (docs/results.md).

    Parameters
    ----------
    heights : ndarray of shape (n,)
        Heights over the table of points near it (within a band a few noise deviations
        wide), metres.
    distance : ndarray of shape (n,)
        Their distances from the sensor, metres.

    Returns
    -------
    float
    """
    heights, distance = np.asarray(heights, dtype=float), np.asarray(distance, dtype=float)
    if len(heights) < 100:
        return 1.0
    ratio = heights / expected_depth_noise(distance)
    spread = 1.4826 * float(np.median(np.abs(ratio - np.median(ratio))))
    return float(np.clip(spread, *NOISE_SCALES))


def step_limit(distance: np.ndarray, angle: float, noise: np.ndarray | None = None) -> np.ndarray:
    """Largest distance between neighbouring pixels on one surface, metres, at range
    ``distance``, for pixels of ``angle`` radians: four pixel footprints (``distance *
    angle`` each: a surface seen at up to about 75 degrees) plus three standard deviations of
    the depth noise on each of the two pixels (``noise``, metres, the shape of ``distance``;
    by default :func:`expected_depth_noise`)."""
    distance = np.asarray(distance, dtype=float)
    noise = expected_depth_noise(distance) if noise is None else noise
    return cast("np.ndarray", 4.0 * angle * distance + 3.0 * np.sqrt(2.0) * noise)


def pixel_angle(points: np.ndarray, sensor: np.ndarray, mask: np.ndarray | None = None) -> float:
    """The angle one pixel spans, radians, measured from the image: the median angle between
    the sensor's rays to horizontally neighbouring points (a Kinect at 640 x 480: 1/525).

    Parameters
    ----------
    points : ndarray of shape (h, w, 3)
        NaN where there is no point.
    sensor : ndarray of shape (3,)
    mask : ndarray of bool, shape (h, w), optional
        The pixels to use (all with a point when None).
    """
    step = max(1, len(points) // 32)  # 32 rows are plenty
    # The rows' rays as three contiguous images: each pass below a pass of one vector.
    rays = np.ascontiguousarray(np.moveaxis(points[::step], -1, 0))
    rays -= np.asarray(sensor, dtype=float)[:, None, None]
    x, y, z = rays
    length = np.sqrt(x * x + y * y + z * z)
    with np.errstate(invalid="ignore", divide="ignore"):
        dot = x[:, :-1] * x[:, 1:] + y[:, :-1] * y[:, 1:] + z[:, :-1] * z[:, 1:]
        cosine = dot / (length[:, :-1] * length[:, 1:])
    usable = np.isfinite(cosine)
    if mask is not None:
        pairs = mask[::step]
        usable &= pairs[:, :-1] & pairs[:, 1:]
    cosine = cosine[usable]
    if len(cosine) == 0:
        return 1.0 / 525.0
    # The median of the angles from the middle cosines alone (the arc cosine is decreasing, so
    # the middle angles are those of the middle cosines): two arc cosines, not one a pair.
    half = len(cosine) // 2
    if len(cosine) % 2:
        return float(np.arccos(np.clip(np.partition(cosine, half)[half], -1.0, 1.0)))
    middle = np.arccos(np.clip(np.partition(cosine, (half - 1, half))[half - 1 : half + 1], -1, 1))
    return float((middle[0] + middle[1]) / 2)


def least_eigenvectors(matrices: np.ndarray) -> np.ndarray:
    """Unit eigenvectors of the least eigenvalues of symmetric 3 x 3 matrices, in closed form
    (the trigonometric solution of the characteristic cubic, then the largest cross product
    of two rows of ``A - lambda I``); ten times faster than ``numpy.linalg.eigh`` on many
    small matrices.

    Parameters
    ----------
    matrices : ndarray of shape (n, 3, 3)

    Returns
    -------
    ndarray of shape (n, 3)
        Unit vectors (sign arbitrary); NaN for a matrix whose least eigenvalue is not single
        (all three equal, as in a zero matrix).
    """
    a = np.asarray(matrices, dtype=float)
    entries = (a[:, 0, 0], a[:, 1, 1], a[:, 2, 2], a[:, 0, 1], a[:, 0, 2], a[:, 1, 2])
    return symmetric_least_eigenvectors(*(np.ascontiguousarray(e) for e in entries)).T


def _third_angle_cosine(r: np.ndarray) -> np.ndarray:
    """``cos(arccos(r) / 3 + 2 pi / 3)`` of ``r`` clipped to [-1, 1], in place (NaN stays):
    the least eigenvalue's from the characteristic cubic's."""
    with np.errstate(invalid="ignore"):
        np.clip(r, -1.0, 1.0, out=r)
        phi = np.arccos(r, out=r)
        phi /= 3.0
        phi += 2.0 * np.pi / 3.0
        return cast("np.ndarray", np.cos(phi, out=phi))


def symmetric_least_eigenvectors(
    a00: np.ndarray,
    a11: np.ndarray,
    a22: np.ndarray,
    a01: np.ndarray,
    a02: np.ndarray,
    a12: np.ndarray,
) -> np.ndarray:
    """:func:`least_eigenvectors` of matrices given by their six distinct entries, each of
    shape (n,); returns shape (3, n), one component a row (each a contiguous vector, which
    keeps every step a fast pass). By numpy's passes, or by two compiled loops around numpy's
    arc cosine and cosine once they pay (:mod:`pqsr.segmentation.compiled_normals`), the same
    numbers either way."""
    cubic, vectors = CUBIC_TERMS.chosen_for(len(a00)), LEAST_VECTORS.chosen_for(len(a00))
    if cubic is not None and vectors is not None:  # pqsr.segmentation.compiled_normals
        six = [np.ascontiguousarray(a, dtype=float) for a in (a00, a11, a22, a01, a02, a12)]
        q, p, r = np.empty(len(a00)), np.empty(len(a00)), np.empty(len(a00))
        cubic(*six, q, p, r)
        normals = np.empty((3, len(a00)))
        vectors(*six, q, p, _third_angle_cosine(r), normals)
        return normals
    # The arithmetic of the closed form, in place where a temporary would be another
    # array of every pixel (fresh memory costs more than these passes).
    q = a00 + a11
    q += a22
    q /= 3.0
    p1 = a01**2
    p1 += a02**2
    p1 += a12**2
    b00, b11, b22 = a00 - q, a11 - q, a22 - q
    p = b00**2
    p += b11**2
    p += b22**2
    p += 2.0 * p1
    p /= 6.0
    np.sqrt(p, out=p)
    with np.errstate(invalid="ignore", divide="ignore"):
        det = b11 * b22  # b00 (b11 b22 - a12^2) - a01 (a01 b22 - a12 a02) + a02 (a01 a12 - b11 a02)
        det -= a12 * a12
        det *= b00
        term = a01 * b22
        term -= a12 * a02
        term *= a01
        det -= term
        np.multiply(a01, a12, out=term)
        term -= b11 * a02
        term *= a02
        det += term
        r = p * p  # p^3 as two products, as the compiled loop computes it
        r *= p
        r *= 2.0
        np.divide(det, r, out=r)
        least = _third_angle_cosine(r)
        least *= 2.0 * p  # q + 2 p cos(phi + 2 pi / 3)
        np.add(q, least, out=least)
        d0, d1, d2 = a00 - least, a11 - least, a22 - least
        # rows (d0, a01, a02), (a01, d1, a12), (a02, a12, d2); their cross products, each
        # entry x y - u v
        crosses = np.empty((3, 3, len(a00)))
        entries = (
            ((a01, a12, a02, d1), (a02, a01, d0, a12), (d0, d1, a01, a01)),
            ((a01, d2, a02, a12), (a02, a02, d0, d2), (d0, a12, a01, a02)),
            ((d1, d2, a12, a12), (a12, a02, a01, d2), (a01, a12, d1, a02)),
        )
        for cross, rows in zip(crosses, entries, strict=True):
            for entry, (x, y, u, v) in zip(cross, rows, strict=True):
                np.multiply(x, y, out=entry)
                entry -= u * v
        squares = crosses * crosses
        l0, l1, l2 = np.sqrt(squares[:, 0] + squares[:, 1] + squares[:, 2])
        # The longest cross product, the first of equal ones, as np.argmax would choose it
        # (in a fraction of its time down the short axis); a matrix's three lengths are all
        # finite or all NaN, so no NaN is passed over.
        first = (l0 >= l1) & (l0 >= l2)
        second = ~first & (l1 >= l2)
        c01, c02, c12 = crosses
        chosen = np.where(first, c01, np.where(second, c02, c12))
        return cast("np.ndarray", chosen / np.where(first, l0, np.where(second, l1, l2)))


def grid_surface(
    points: np.ndarray, mask: np.ndarray, sensor: np.ndarray, radius: int
) -> tuple[np.ndarray, np.ndarray]:
    """Surface normals and window centroids of an organised cloud from its pixels' square
    neighbourhoods: each window's moments (the count, the coordinates and their six
    products, summed over its masked pixels) are box sums of ten images
    (:func:`window_sums`), gathered at the mask.

    Parameters
    ----------
    points : ndarray of shape (h, w, 3)
        The image's points (any value where ``mask`` is False).
    mask : ndarray of bool, shape (h, w)
        Pixels to use; a window's normal is fitted to its masked pixels only.
    sensor : ndarray of shape (3,)
        Where the sensor is; each normal is turned towards it.
    radius : int
        The window is ``2 radius + 1`` pixels square.

    Returns
    -------
    normals : ndarray of shape (3, h, w)
        The normals' three components as images (channels first, as the fold tests read
        them), NaN off the mask and where a window holds fewer than three pixels.
    centroids : ndarray of shape (3, h, w)
        The mean of each window's masked points, NaN where its normal is.
    """
    out = np.full((3, *mask.shape), np.nan)
    centroids = out.copy()
    # The masked pixels by their flat positions: gathering and scattering by index is many
    # times quicker than by a boolean image, and ``.flat`` assignment slower still.
    flat = np.flatnonzero(mask)
    chosen = np.take(points.reshape(-1, 3), flat, axis=0)
    n = len(chosen)
    if n == 0:
        return out, centroids
    mean = np.ones(n) @ chosen / n
    centred = np.ascontiguousarray((chosen - mean).T)  # centred: the sums stay accurate
    sums = window_sums(centred, flat, mask.shape, radius)
    count = sums[0]
    usable = count >= 2.5  # at least three pixels in the window
    centre = sums[1:4] / count
    moment = sums[4:] / count
    covariance = [moment[k] - centre[i] * centre[j] for k, (i, j) in enumerate(PRODUCTS)]
    c00, c01, c02, c11, c12, c22 = covariance
    normals = symmetric_least_eigenvectors(c00, c11, c22, c01, c02, c12)
    towards = sensor[:, None] - chosen.T
    normals *= np.where(np.einsum("cn,cn->n", normals, towards) < 0, -1.0, 1.0)
    normals[:, ~usable] = np.nan
    centre += mean[:, None]
    centre[:, ~usable] = np.nan
    for c in range(3):
        out[c].reshape(-1)[flat] = normals[c]
        centroids[c].reshape(-1)[flat] = centre[c]
    return out, centroids


PRODUCTS = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
"""The coordinates' products whose window sums :func:`window_sums` takes, in its order."""


def window_sums(
    centred: np.ndarray, flat: np.ndarray, shape: tuple[int, int], radius: int
) -> np.ndarray:
    """Each masked pixel's sums over its ``(2 radius + 1)``-pixel square window of the ten
    moments of the masked pixels in it: their count, their (centred) coordinates, and the
    coordinates' :data:`PRODUCTS`; pixels beyond the image count as unmasked.

    Each moment is scattered into a zero image padded by ``radius``, summed along rows as
    ``((v_0 + v_1) + v_2) + ...`` over the window's columns, then so down the columns of
    those sums, and read at the mask: the order a compiled loop repeats bit for bit
    (:mod:`pqsr.segmentation.compiled_moments`), which it takes once that pays. (A
    running sum, as scipy's uniform filter makes, is no quicker in numpy and not to be
    repeated in a loop without relying on scipy's own order.)

    Parameters
    ----------
    centred : ndarray of shape (3, n)
        The masked pixels' coordinates, less their mean (contiguous rows).
    flat : ndarray of int, shape (n,)
        Their positions in the image, row-major, increasing.
    shape : tuple of int
        The image's ``(h, w)``.
    radius : int

    Returns
    -------
    ndarray of shape (10, n)
        The count, the three coordinates' sums and the six products' sums, a row each.
    """
    h, w = shape
    size, n = 2 * radius + 1, len(flat)
    sums = np.empty((10, n))
    wide = w + 2 * radius  # the padded image's width
    padded = np.zeros((h + 2 * radius, wide))
    rows, cols = np.divmod(flat, w)
    read = rows * wide + cols  # pixel (r, c)'s sums at r wide + c of the passes below
    at = read + radius * (wide + 1)  # the masked pixels in the padded image
    compiled = WINDOW_SUMS.chosen_for(padded.size)
    if compiled is not None:  # the same sums, row by row (pqsr.segmentation.compiled_moments)
        horizontal, vertical = np.empty((h + 2 * radius, w)), np.empty((h, w))
        contiguous = np.ascontiguousarray(centred, dtype=float)
        positions = np.ascontiguousarray(flat, dtype=np.int64)
        compiled(contiguous, positions, at, int(radius), padded, horizontal, vertical, sums)
        return sums
    # The passes run over the padded image as one flat run of pixels, so each is one
    # contiguous pass: a sum along a row is read at the first w pixels of the row (the others
    # run into the next row, and are never read), and a sum down the columns is that of
    # pixels ``wide`` apart; pixel (r, c)'s sums are then at ``r wide + c``.
    pixels = padded.reshape(-1)  # a view: writing it writes the padded image
    along = np.empty(len(pixels) - 2 * radius)
    down = np.empty((h - 1) * wide + w)
    for k in range(10):
        if k == 0:
            values: np.ndarray | float = 1.0
        elif k < 4:
            values = centred[k - 1]
        else:
            i, j = PRODUCTS[k - 4]
            values = np.multiply(centred[i], centred[j], out=sums[k])  # overwritten below
        pixels[at] = values
        _run_sums(pixels, size, 1, along)
        _run_sums(along, size, wide, down)
        np.take(down, read, out=sums[k])
    return sums


def _run_sums(values: np.ndarray, size: int, apart: int, out: np.ndarray) -> None:
    """``out[i]``: the sum of ``size`` of ``values`` from ``i`` on, ``apart`` from one another,
    as ``((v_0 + v_1) + v_2) + ...``, for the first ``len(out)`` of them."""
    n = len(out)
    if size == 1:
        np.copyto(out, values[:n])
    else:
        np.add(values[:n], values[apart : apart + n], out=out)
    for t in range(2, size):
        out += values[t * apart : t * apart + n]


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Dot products along the first axis of two (3, h, w) arrays: shape (h, w)."""
    return cast("np.ndarray", a[0] * b[0] + a[1] * b[1] + a[2] * b[2])


def _shifted(h: int, w: int, rows: int, cols: int, reach: int) -> tuple[tuple[slice, slice], ...]:
    """Views of an (h, w) image: the pixels ``reach`` before (a) and after (b) one another
    along the offset ``(rows, cols)`` of :data:`NEIGHBOURS`, and the pixels midway."""
    ra, rb = slice(0, h - reach * rows), slice(reach * rows, h)
    if cols >= 0:
        ca, cb = slice(0, w - reach * cols), slice(reach * cols, w)
    else:
        ca, cb = slice(reach, w), slice(0, w - reach)
    half = reach // 2
    middle = (
        slice(half * rows, h - half * rows),
        slice(half * abs(cols), w - half * abs(cols)) if cols else slice(0, w),
    )
    return (ra, ca), (rb, cb), middle


def fold_pixels(
    points: np.ndarray,
    normals: np.ndarray,
    limit: np.ndarray,
    step: int,
    concave_angle: float,
    sharp_angle: float,
    centroids: np.ndarray | None = None,
    step_offset: float | np.ndarray | None = None,
    step_angle: float = np.deg2rad(40.0),
) -> tuple[np.ndarray, np.ndarray]:
    """Pixels where the surface folds inwards, steps, or turns sharply (see the module
    docstring).

    Parameters
    ----------
    points, normals : ndarray of shape (h, w, 3)
        NaN where there is no point (or no normal).
    limit : ndarray of shape (h, w)
        Neighbour step of each pixel (:func:`step_limit`); the two pixels compared must be
        within ``2 step`` such steps of each other, so on one surface.
    step : int
        Pixels to either side whose normals are compared.
    concave_angle, sharp_angle : float
        Radians.
    centroids : ndarray of shape (h, w, 3), optional
        The windows' centroids (:func:`grid_surface`); with ``step_offset``, steps are
        found too.
    step_offset : float or ndarray of shape (h, w), optional
        Metres, or metres at each pixel: the centroids ``step`` pixels to either side of a
        step lie farther apart than this along the normals' bisector.
    step_angle : float
        Radians: the normals across a step agree within this.

    Returns
    -------
    concave, sharp : ndarray of bool, shape (h, w)
        Pixels on an inward fold or a step, and on a sharp turn (a rim) that is neither.
    """
    points, normals = np.moveaxis(points, -1, 0), np.moveaxis(normals, -1, 0)  # (3, h, w) views
    h, w = points.shape[1:]
    steps = None  # (centroids channels first, squared step heights) when steps are sought
    if centroids is not None and step_offset is not None:
        height = np.broadcast_to(np.asarray(step_offset, dtype=float), (h, w))
        steps = (np.moveaxis(centroids, -1, 0), height * height)
    cos_step = np.cos(step_angle)
    cos_concave, cos_sharp = np.cos(concave_angle), np.cos(sharp_angle)
    fold = np.zeros((h, w), dtype=bool)
    sharp_turn = np.zeros((h, w), dtype=bool)
    if h <= 2 * step or w <= 2 * step:
        return fold, sharp_turn
    compiled = FOLD_TESTS.chosen_for(len(NEIGHBOURS) * h * w)
    if compiled is not None:  # the same tests, pixel by pixel (pqsr.segmentation.compiled_folds)
        centres_of, squared = (points, limit) if steps is None else steps  # unread without steps
        compiled(
            np.ascontiguousarray(points, dtype=float),
            np.ascontiguousarray(normals, dtype=float),
            np.ascontiguousarray(centres_of, dtype=float),
            np.ascontiguousarray(limit, dtype=float),
            np.ascontiguousarray(squared, dtype=float),
            int(step),
            float(cos_concave),
            float(cos_sharp),
            float(cos_step),
            steps is not None,
            fold,
            sharp_turn,
        )
        return fold, sharp_turn & ~fold
    with np.errstate(invalid="ignore", divide="ignore"):
        for rows, cols in NEIGHBOURS:
            (ra, ca), (rb, cb), centres = _shifted(h, w, rows, cols, 2 * step)
            x_a, x_b = points[:, ra, ca], points[:, rb, cb]
            n_a, n_b = normals[:, ra, ca], normals[:, rb, cb]
            across = x_a - x_b
            distance = np.sqrt(_dot(across, across))
            cosine = _dot(n_a, n_b)
            same_surface = distance < 2 * step * limit[centres]
            # (n_a - n_b) . (x_a - x_b) / |x_a - x_b| < -0.02: the normals meet inwards
            concave = (_dot(n_a - n_b, across) < -0.02 * distance) & (cosine < cos_concave)
            fold[centres] |= same_surface & concave
            sharp_turn[centres] |= same_surface & (cosine < cos_sharp)
            if steps is not None:
                # along the normals' bisector (n_a + n_b, of length sqrt(2 + 2 cos)): an
                # arc's chord is square to it, a step between parallel faces is along it;
                # compared squared, without a square root
                centres_of, squared_height = steps
                apart = _dot(n_a + n_b, centres_of[:, ra, ca] - centres_of[:, rb, cb])
                far = apart * apart > squared_height[centres] * (2.0 + 2.0 * cosine)
                fold[centres] |= same_surface & far & (cosine > cos_step)
    return fold, sharp_turn & ~fold


def _regrow(patch: np.ndarray, i: np.ndarray, j: np.ndarray, rings: int) -> np.ndarray:
    """Each unlabelled node (-1) takes the label of the nearest labelled node, in hops along
    the edges ``(i, j)``, within ``rings`` hops: ring by ring, every unlabelled node with a
    neighbour labelled in an earlier ring takes the smallest of those neighbours' labels (a
    multi-source breadth-first search, its ties settled by the label)."""
    unlabelled = patch < 0
    if unlabelled.all() or not unlabelled.any():
        return patch.copy()
    compiled = REGROWING.chosen_for(len(i))
    if compiled is not None:  # the same rule, edge by edge (pqsr.segmentation.compiled_graph)
        grown = np.empty(len(patch), dtype=np.int64)
        compiled(
            np.ascontiguousarray(patch, dtype=np.int64),
            np.ascontiguousarray(i, dtype=np.int64),
            np.ascontiguousarray(j, dtype=np.int64),
            int(rings),
            grown,
        )
        return grown
    grown = patch.copy()
    touching = unlabelled[i] | unlabelled[j]  # edges inside a labelled patch never matter
    i, j = i[touching], j[touching]
    # Each edge both ways, kept while its head (into) is unlabelled: tail -> head.
    into, tail = np.concatenate([i, j]), np.concatenate([j, i])
    open_ = unlabelled[into]
    into, tail = into[open_], tail[open_]
    for _ in range(rings):
        label = grown[tail]  # as the ring before left them
        reached = label >= 0
        if not reached.any():
            break
        heads, labels = into[reached], label[reached]
        order = np.lexsort((labels, heads))  # by head, then label: the smallest first
        heads, labels = heads[order], labels[order]
        first = np.ones(len(heads), dtype=bool)
        first[1:] = heads[1:] != heads[:-1]
        grown[heads[first]] = labels[first]
        open_ = grown[into] < 0
        into, tail = into[open_], tail[open_]
    return grown


def grid_segments(
    points: np.ndarray,
    mask: np.ndarray,
    sensor: np.ndarray,
    radius: int = 3,
    step: int = 5,
    concave_angle: float = np.deg2rad(40.0),
    sharp_angle: float = np.deg2rad(120.0),
    min_patch: int = 50,
    regrow: int = 20,
    attach_fraction: float = 0.25,
    colours: np.ndarray | None = None,
    colour_tolerance: float | None = None,
    step_noise: float | None = None,
    step_angle: float = np.deg2rad(40.0),
    noise_scale: float = 1.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Parts and objects of the masked pixels of an organised cloud (see the module
    docstring).

    Parameters
    ----------
    points : ndarray of shape (h, w, 3)
        The image's points, in the sensor's frame or any other (NaN or anything off the mask).
    mask : ndarray of bool, shape (h, w)
        Pixels to segment: the points over the table.
    sensor : ndarray of shape (3,)
        Where the sensor is, in the points' frame.
    radius, step, concave_angle, sharp_angle, min_patch, regrow, attach_fraction
        See the module docstring; angles in radians, ``regrow`` the pixel rings regrown.
    colours : ndarray of shape (h, w, 3), optional
        RGB of each pixel: a small part is attached to a larger only when their mean colours
        are within ``colour_tolerance`` (RGB distance; None: whatever their colours).
    step_noise : float, optional
        A step of the surface higher than this many standard deviations of the depth noise
        at its range (:func:`expected_depth_noise` times ``noise_scale``) parts it as an
        inward fold does (:func:`fold_pixels`); None: steps part nothing.
    step_angle : float
        Radians: the most the normals may turn across a step.
    noise_scale : float
        This sensor's depth noise over :func:`expected_depth_noise`
        (:func:`depth_noise_scale`): it scales the step limit and the steps' threshold.

    Returns
    -------
    parts, objects : ndarray of int, shape (h, w)
        A part and an object per pixel, each ``0 .. m - 1`` in no particular order, -1 off
        the mask and for pixels no part reached; every part lies in one object.
    """
    h, w = mask.shape
    parts = np.full((h, w), -1, dtype=np.int64)
    objects = parts.copy()
    rows, cols = np.nonzero(mask)
    if len(rows) == 0:
        return parts, objects
    pad = radius + step + 1  # work on the crop around the masked pixels
    r0, r1 = max(rows.min() - pad, 0), min(rows.max() + pad + 1, h)
    c0, c1 = max(cols.min() - pad, 0), min(cols.max() + pad + 1, w)
    crop_mask, crop = mask[r0:r1, c0:c1], points[r0:r1, c0:c1]
    # The pixels' angle from 32 rows of the whole crop (pixel_angle's own choice of rows),
    # so the same for every region; each region's points are then masked on its box alone.
    some = slice(None, None, max(1, len(crop) // 32))
    angle = pixel_angle(crop[some], sensor, crop_mask[some])
    crop_colours = None if colours is None else colours[r0:r1, c0:c1]
    numbered = [0, 0]  # parts and objects numbered so far
    for region, inside in _regions(crop_mask, radius + step, min_patch, pad):
        patch, whole = _region_segments(
            np.where(inside[..., None], crop[region], np.nan),
            inside,
            sensor,
            angle,
            radius,
            step,
            concave_angle,
            sharp_angle,
            min_patch,
            regrow,
            attach_fraction,
            None if crop_colours is None else crop_colours[region],
            colour_tolerance,
            step_noise,
            step_angle,
            noise_scale,
        )
        for out, labels, k in ((parts, patch, 0), (objects, whole, 1)):
            view = out[r0:r1, c0:c1][region]  # a view: writing it writes ``out``
            view[inside] = np.where(labels >= 0, labels + numbered[k], -1)
            numbered[k] += int(labels.max()) + 1
    return parts, objects


def _regions(
    mask: np.ndarray, reach: int, least: int, pad: int
) -> list[tuple[tuple[slice, slice], np.ndarray]]:
    """The masked pixels in groups that share nothing: pixels at most ``reach`` pixels apart
    (Chebyshev; the windows' radius and the fold tests' step) are always in one group, so no
    window, fold test or edge of one group reads a pixel of another, and each can be
    segmented alone, on its own box (grown by ``pad``) rather than on the whole crop, which
    is mostly table between the objects. A group of fewer than ``least`` pixels makes no
    patch of ``least`` pixels and is left out: its pixels would stay unlabelled anyway.

    Returns
    -------
    list of (box, inside)
        ``box``: the group's rows and columns in ``mask``; ``inside``: ndarray of bool, the
        shape of ``mask[box]``, the group's pixels.
    """
    half = (reach + 1) // 2  # squares of half-width ``half`` meet when pixels are ``reach`` apart
    grown = square_dilation(mask, half)
    labels, count = ndimage.label(grown, structure=np.ones((3, 3), dtype=bool))
    sizes = np.bincount(labels[mask], minlength=count + 1)
    h, w = mask.shape
    extra = max(pad - half, 0)  # from a grown group's box to its pixels' box and the pad
    out = []
    for number, box in enumerate(ndimage.find_objects(labels), start=1):
        if box is None or sizes[number] < least:
            continue
        region = (
            slice(max(box[0].start - extra, 0), min(box[0].stop + extra, h)),
            slice(max(box[1].start - extra, 0), min(box[1].stop + extra, w)),
        )
        out.append((region, mask[region] & (labels[region] == number)))
    return out


def _region_segments(
    crop: np.ndarray,
    crop_mask: np.ndarray,
    sensor: np.ndarray,
    angle: float,
    radius: int,
    step: int,
    concave_angle: float,
    sharp_angle: float,
    min_patch: int,
    regrow: int,
    attach_fraction: float,
    colours: np.ndarray | None,
    colour_tolerance: float | None,
    step_noise: float | None,
    step_angle: float,
    noise_scale: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Parts and objects of one region of :func:`grid_segments` (its steps 1-5), on the
    region's box: ``crop`` NaN off ``crop_mask``, ``angle`` the pixels' (:func:`pixel_angle`).

    Returns
    -------
    parts, objects : ndarray of int, shape (m,)
        Of the masked pixels in row-major order, ``0 .. k - 1``, -1 where no part reached.
    """
    channels = np.ascontiguousarray(np.moveaxis(crop, -1, 0))  # (3, h, w): contiguous images
    normals, centroids = grid_surface(crop, crop_mask, sensor, radius)
    offset = channels - np.asarray(sensor, dtype=float)[:, None, None]
    distance = np.sqrt(_dot(offset, offset))
    noise = noise_scale * expected_depth_noise(distance)
    limit = step_limit(distance, angle, noise)
    concave, sharp = fold_pixels(
        np.moveaxis(channels, 0, -1),
        np.moveaxis(normals, 0, -1),
        limit,
        step,
        concave_angle,
        sharp_angle,
        np.moveaxis(centroids, 0, -1),
        None if step_noise is None else step_noise * noise,
        step_angle,
    )
    fold = (concave | sharp) & crop_mask

    # Neighbouring pixels closer than the step limit, found on the image: each offset of the
    # 8-neighbourhood once, as views of a pixel (a) and its neighbour (b).
    flat = np.flatnonzero(crop_mask)  # the masked pixels by position (indexing by it is quick)
    node = np.full(crop_mask.shape, -1, dtype=np.int64)
    node.reshape(-1)[flat] = np.arange(len(flat))
    i, j = _neighbour_edges(channels, limit * limit, node)
    off_fold = ~fold.reshape(-1)[flat]
    joined = off_fold[i] & off_fold[j]
    patch = _components(i[joined], j[joined], len(off_fold))
    size = np.bincount(patch[off_fold], minlength=patch.max() + 1)
    patch[~off_fold] = -1
    patch[off_fold & (size[np.maximum(patch, 0)] < min_patch)] = -1
    patch = _regrow(patch, i, j, regrow)
    kept = patch >= 0
    present = np.bincount(patch[kept]) > 0  # numbered 0 .. m - 1 in their order
    patch[kept] = (np.cumsum(present) - 1)[patch[kept]]
    mean_colour = None
    if colours is not None and colour_tolerance is not None and patch.max() >= 0:
        rows = np.flatnonzero(patch >= 0)
        labelled = patch[rows]
        # Each channel of the labelled pixels' colours as a contiguous vector of weights.
        rgb = np.take(np.ascontiguousarray(colours).reshape(-1, 3), flat[rows], axis=0)
        channels_rgb = np.ascontiguousarray(rgb.T, dtype=float)
        count = np.bincount(labelled, minlength=patch.max() + 1)
        sums = [np.bincount(labelled, channels_rgb[c], len(count)) for c in range(3)]
        mean_colour = np.stack(sums, axis=1) / np.maximum(count, 1)[:, None]
    whole = _objects_of_parts(
        patch, i, j, concave.reshape(-1)[flat], attach_fraction, mean_colour, colour_tolerance
    )
    return patch, whole


def _objects_of_parts(
    part: np.ndarray,
    i: np.ndarray,
    j: np.ndarray,
    concave: np.ndarray,
    attach_fraction: float,
    mean_colour: np.ndarray | None = None,
    colour_tolerance: float | None = None,
) -> np.ndarray:
    """Objects as unions of neighbouring parts (see the module docstring): two parts are one
    object unless most of their border is an inward fold; across a fold, a part of fewer than
    ``attach_fraction`` of a neighbour's pixels joins the one neighbour it shares most border
    with; then the same between the objects so made (sizes, colours and borders summed over
    their parts), until none joins another, an object whose largest part borders no larger
    part joining whatever its colour.

    Parameters
    ----------
    part : ndarray of int, shape (n,)
        Part of each pixel, ``0 .. k - 1``, -1 for none.
    i, j : ndarray of int, shape (e,)
        Neighbouring pixels (on one surface).
    concave : ndarray of bool, shape (n,)
        Pixels on an inward fold.
    attach_fraction : float
    mean_colour : ndarray of shape (k, 3), optional
        Each part's mean RGB; a part is then attached only to one of a colour within
        ``colour_tolerance`` (a handle is its mug's colour; a small box on a large one seldom).
    colour_tolerance : float, optional

    Returns
    -------
    ndarray of int, shape (n,)
        Object of each pixel, ``0 .. m - 1``, -1 where ``part`` is.
    """
    kept = part >= 0
    if not kept.any():
        return part.copy()
    count = int(part.max()) + 1
    size = np.bincount(part[kept], minlength=count)
    of_i, of_j = part[i], part[j]  # each gathered once: the edges are four for each pixel
    border = np.flatnonzero((of_i != of_j) & (of_i >= 0) & (of_j >= 0))
    of_i, of_j = of_i[border], of_j[border]
    a, b = np.minimum(of_i, of_j), np.maximum(of_i, of_j)
    inward = concave[i[border]] | concave[j[border]]
    pair = a * count + b
    pairs, where = np.unique(pair, return_inverse=True)
    edges = np.bincount(where, minlength=len(pairs))
    folded = np.bincount(where, weights=inward, minlength=len(pairs))
    first, second = pairs // count, pairs % count
    join = folded <= edges / 2  # a rim, or no fold at all: one surface goes on
    # A small part folded against a larger one is attached to it (a handle, a monitor's
    # neck), to the one it shares most border with only, so it never bridges two objects.
    join |= _attachments(first, second, edges, size, mean_colour, attach_fraction, colour_tolerance)
    whole = _components(first[join], second[join], count)
    # Then the same between the objects so made, until none is attached: a monitor's base
    # borders its neck, smaller than the base, and reaches the panel only through it; once
    # the neck is the panel's, the base is a small part folded against the monitor. The
    # colour test keeps a small object apart from a larger one of another colour that it
    # stands on or against, and such an object borders a larger part; a part that borders
    # none (the base) was never the smaller of a pair, and is attached whatever its colour:
    # a flat base is lit otherwise than the upright panel it belongs to.
    borders_larger = np.zeros(count, dtype=bool)
    borders_larger[first[size[second] > size[first]]] = True
    borders_larger[second[size[first] > size[second]]] = True
    for _ in range(count):
        n_objects = int(whole.max()) + 1
        unit_size = np.bincount(whole, weights=size, minlength=n_objects)
        unit_colour = None
        if mean_colour is not None and colour_tolerance is not None:  # only to be compared
            sums = [np.bincount(whole, mean_colour[:, c] * size, n_objects) for c in range(3)]
            unit_colour = np.stack(sums, axis=1) / np.maximum(unit_size, 1)[:, None]
        u, v = whole[first], whole[second]
        across = u != v
        if not across.any():
            break
        low, high = np.minimum(u, v)[across], np.maximum(u, v)[across]
        unit_pairs, unit_where = np.unique(low * n_objects + high, return_inverse=True)
        unit_edges = np.bincount(unit_where, weights=edges[across], minlength=len(unit_pairs))
        uf, us = unit_pairs // n_objects, unit_pairs % n_objects
        by_unit = np.lexsort((size, whole))  # each unit's parts, smallest to largest
        last = np.r_[whole[by_unit][1:] != whole[by_unit][:-1], True]
        exempt = ~borders_larger[by_unit[last]]  # by its largest part
        more = _attachments(
            uf, us, unit_edges, unit_size, unit_colour, attach_fraction, colour_tolerance, exempt
        )
        if not more.any():
            break
        whole = _components(uf[more], us[more], n_objects)[whole]
    out = np.full(len(part), -1, dtype=np.int64)
    out[kept] = np.unique(whole, return_inverse=True)[1][part[kept]]
    return out


def _attachments(
    first: np.ndarray,
    second: np.ndarray,
    edges: np.ndarray,
    size: np.ndarray,
    mean_colour: np.ndarray | None,
    attach_fraction: float,
    colour_tolerance: float | None,
    exempt: np.ndarray | None = None,
) -> np.ndarray:
    """Which bordering pairs of units (parts, or objects of parts) attach the smaller to the
    larger (:func:`_objects_of_parts`): the smaller holds under ``attach_fraction`` of the
    larger's pixels, their mean colours (``mean_colour``, one row a unit) lie within
    ``colour_tolerance`` unless the smaller is ``exempt`` (boolean, one per unit), and of
    the pairs so qualifying the smaller is in, this one has the longest border (``edges``).
    Boolean, one per pair."""
    smaller = np.where(size[first] <= size[second], first, second)
    larger = np.where(size[first] <= size[second], second, first)
    small = size[smaller] < attach_fraction * size[larger]
    if mean_colour is not None and colour_tolerance is not None:
        apart = np.linalg.norm(mean_colour[smaller] - mean_colour[larger], axis=1)
        ok = apart < colour_tolerance
        if exempt is not None:
            ok |= exempt[smaller]
        small &= ok
    join = np.zeros(len(first), dtype=bool)
    attached = np.flatnonzero(small)
    if len(attached):
        order = attached[np.lexsort((-edges[attached], smaller[attached]))]
        first_of_each = np.r_[True, smaller[order][1:] != smaller[order][:-1]]
        join[order[first_of_each]] = True  # by small unit, its longest border
    return join


def _neighbour_edges(
    channels: np.ndarray, squared_limit: np.ndarray, node: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The graph's edges: the nodes of each pair of 8-neighbouring pixels whose points lie
    closer than the first's step limit, offset by offset of :data:`NEIGHBOURS`, each in
    row-major order; by numpy's passes over shifted views, or one compiled loop once that
    pays (:mod:`pqsr.segmentation.compiled_graph`), the same edges in the same order.

    Parameters
    ----------
    channels : ndarray of shape (3, h, w)
        The points, NaN where there is none.
    squared_limit : ndarray of shape (h, w)
    node : ndarray of int64, shape (h, w)

    Returns
    -------
    first, second : ndarray of int64, shape (e,)
    """
    h, w = squared_limit.shape
    compiled = EDGES.chosen_for(len(NEIGHBOURS) * h * w)
    if compiled is not None:
        first, second = np.empty(4 * h * w, dtype=np.int64), np.empty(4 * h * w, dtype=np.int64)
        count = np.zeros(1, dtype=np.int64)
        compiled(
            np.ascontiguousarray(channels, dtype=float),
            np.ascontiguousarray(squared_limit, dtype=float),
            np.ascontiguousarray(node, dtype=np.int64),
            first,
            second,
            count,
        )
        return first[: count[0]], second[: count[0]]
    firsts, seconds = [], []
    with np.errstate(invalid="ignore"):
        for dr, dc in NEIGHBOURS:
            (ra, ca), (rb, cb), _ = _shifted(h, w, dr, dc, 1)
            gap = channels[:, ra, ca] - channels[:, rb, cb]  # NaN where either has no point
            near = _dot(gap, gap) < squared_limit[ra, ca]
            firsts.append(node[ra, ca][near])
            seconds.append(node[rb, cb][near])
    return np.concatenate(firsts), np.concatenate(seconds)


def _components(first: np.ndarray, second: np.ndarray, count: int) -> np.ndarray:
    """The connected component of each of ``count`` nodes joined by the edges given,
    numbered by their smallest nodes: by scipy's sparse graphs, or by one compiled loop once
    that pays (:mod:`pqsr.segmentation.compiled_graph`), the same numbers either way."""
    compiled = COMPONENTS.chosen_for(len(first))
    if compiled is not None:
        out = np.empty(count, dtype=np.int64)
        compiled(
            np.ascontiguousarray(first, dtype=np.int64),
            np.ascontiguousarray(second, dtype=np.int64),
            int(count),
            out,
        )
        return out
    graph = coo_matrix((np.ones(len(first)), (first, second)), shape=(count, count))
    return cast("np.ndarray", connected_components(graph, directed=False)[1])
