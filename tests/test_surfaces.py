"""The image-grid segmentation (pqsr.segmentation.surfaces) and the support plane found without an
up: formulas by hand, folds on hand-made surfaces, a rendered scene of stacked boxes and a mug,
and the labelled Kinect clouds of the Object Segmentation Database when they are there."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import DATA, need
from scipy.spatial import ConvexHull

from pqsr.core.geometry import minimum_area_rectangle, quaternion_matrix
from pqsr.io.clouds import PointCloud
from pqsr.segmentation.objects import segment_cloud
from pqsr.segmentation.plane import OPTICAL_UP, SegmentationError, SegmentationParams, rough_up
from pqsr.segmentation.surfaces import (
    depth_noise_scale,
    expected_depth_noise,
    fold_pixels,
    grid_surface,
    least_eigenvectors,
    step_limit,
)

MOSD = DATA / "mosd" / "learn"


@pytest.fixture(scope="module")
def desk():
    from cloudgen import desk_cloud

    return desk_cloud()


def test_least_eigenvectors_are_numpys():
    rng = np.random.default_rng(0)
    a = rng.normal(size=(500, 3, 3))
    matrices = a @ a.transpose(0, 2, 1)
    matrices[0] = np.diag([3.0, 1e-9, 2.0])  # a flat patch: least along y
    matrices[1] = np.diag([1e-4, 1e-4, 1e-12])  # noise-free plane at a metre's scale
    ours = least_eigenvectors(matrices)
    theirs = np.linalg.eigh(matrices)[1][:, :, 0]
    np.testing.assert_allclose(np.abs(np.einsum("ij,ij->i", ours, theirs)), 1.0, atol=1e-9)
    np.testing.assert_allclose(np.abs(ours[0]), [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(np.abs(ours[1]), [0, 0, 1], atol=1e-9)


def window_sums_by_loops(values: np.ndarray, mask: np.ndarray, radius: int) -> np.ndarray:
    """Each masked pixel's sum of ``values`` (an (h, w) image, 0 off the mask) over its
    window, by plain loops: along each row of the window first, ``((v_0 + v_1) + v_2) + ...``
    with the pixels beyond the image as 0, then those row sums down the window the same way."""
    h, w = mask.shape
    out = []
    for r, c in zip(*np.nonzero(mask), strict=True):
        rows = []
        for rr in range(r - radius, r + radius + 1):
            total = 0.0
            for t, cc in enumerate(range(c - radius, c + radius + 1)):
                inside = 0 <= rr < h and 0 <= cc < w
                value = float(values[rr, cc]) if inside else 0.0
                total = value if t == 0 else total + value
            rows.append(total)
        total = rows[0]
        for row in rows[1:]:
            total += row
        out.append(total)
    return np.array(out)


def test_window_sums_by_hand():
    """A 3 x 4 image with pixels (0, 0), (0, 1), (1, 1) and (2, 3) masked, coordinates
    x = 1, 2, 3, 4 (y = 0, z = 0.5 x): with radius 1, pixel (0, 0)'s window holds the first
    three, so a count of 3, a sum of x of 6, of z of 3 and of x z of (1 + 4 + 9) / 2 = 7;
    pixel (2, 3)'s holds only itself: 1, 4, 2 and 8."""
    from pqsr.segmentation.surfaces import window_sums

    mask = np.zeros((3, 4), dtype=bool)
    mask[[0, 0, 1, 2], [0, 1, 1, 3]] = True
    x = np.array([1.0, 2.0, 3.0, 4.0])
    centred = np.stack([x, np.zeros(4), 0.5 * x])
    sums = window_sums(centred, np.flatnonzero(mask), mask.shape, 1)
    assert sums.shape == (10, 4)
    np.testing.assert_array_equal(sums[[0, 1, 3, 6], 0], [3.0, 6.0, 3.0, 7.0])  # count, x, z, xz
    np.testing.assert_array_equal(sums[[0, 1, 3, 6], 3], [1.0, 4.0, 2.0, 8.0])
    np.testing.assert_array_equal(sums[[2, 5, 7, 8]], 0.0)  # every product with y


def test_window_sums_are_each_windows_sums_in_their_order():
    """Every moment of every masked pixel is the sum of its window's masked pixels, added
    along the window's rows and then down them, bit for bit (the order the compiled loop
    repeats), for windows of 1, 3, 7 and 11 pixels and images smaller than a window."""
    from pqsr.segmentation.surfaces import PRODUCTS, window_sums

    rng = np.random.default_rng(5)
    for h, w, radius in ((12, 15, 3), (9, 7, 1), (4, 3, 5), (6, 8, 0)):
        mask = rng.random((h, w)) < 0.7
        flat = np.flatnonzero(mask)
        centred = rng.normal(size=(3, len(flat)))
        sums = window_sums(centred, flat, (h, w), radius)
        moments = [np.ones(len(flat)), *centred]
        moments += [centred[i] * centred[j] for i, j in PRODUCTS]
        for k, moment in enumerate(moments):
            image = np.zeros((h, w))
            image[mask] = moment
            np.testing.assert_array_equal(sums[k], window_sums_by_loops(image, mask, radius))


def test_grid_surface_centroids_are_the_windows_means():
    """Each masked pixel's centroid is the mean of its 7 x 7 window's masked points (to
    rounding: the sums are of centred points), NaN where the window holds fewer than three
    and off the mask."""
    from scipy import ndimage

    rng = np.random.default_rng(5)
    h, w = 40, 50
    points = rng.normal(size=(h, w, 3)) * [0.2, 0.2, 0.01] + [0.0, 0.0, 1.0]
    mask = rng.random((h, w)) < 0.7
    mask[:12] = False  # a band with no pixel but two alone, whose windows hold too few
    mask[3, 10] = mask[3, 30] = True
    normals, centroids = grid_surface(points, mask, np.zeros(3), 3)
    count = ndimage.uniform_filter(mask.astype(float), 7, mode="constant") * 49
    sums = [
        ndimage.uniform_filter(np.where(mask, points[..., c], 0.0), 7, mode="constant") * 49
        for c in range(3)
    ]
    with np.errstate(invalid="ignore", divide="ignore"):  # 0 / 0 beyond the mask's reach
        expected = np.stack(sums) / count
    usable = mask & (count >= 2.5)
    np.testing.assert_allclose(centroids[:, usable], expected[:, usable], rtol=0, atol=1e-12)
    assert np.isnan(centroids[:, mask & ~usable]).all() and (mask & ~usable).any()
    assert np.isnan(centroids[:, ~mask]).all() and np.isnan(normals[:, ~mask]).all()


def test_depth_noise_and_step_limit_by_hand():
    assert expected_depth_noise(1.4) == pytest.approx(0.0012 + 0.0019 * 1.0)
    assert expected_depth_noise(0.4) == pytest.approx(0.0012)
    # 4 footprints of 2 mm, plus 3 sqrt(2) sigma at 1 m: 0.0012 + 0.0019 * 0.36 = 0.001884.
    assert step_limit(1.0, 0.002) == pytest.approx(0.008 + 3 * np.sqrt(2) * 0.001884)


def test_pixel_angle_by_hand():
    """Rays 0.002 rad apart along each row but the last pair, 0.01 apart: the median of the
    pairs is 0.002. The mask leaves pixels out as NaN does; an even count takes the mean of
    the two middle angles (0.002 and 0.01 -> 0.006), as np.median would."""
    from pqsr.segmentation.surfaces import pixel_angle

    angles = np.array([0.0, 0.002, 0.004, 0.014])  # pairs 0.002, 0.002, 0.010
    rays = np.stack([np.sin(angles), np.zeros(4), np.cos(angles)], axis=1)
    sensor = np.array([0.1, 0.2, 0.3])
    # Two rows of 4 pixels, the first at different ranges along the same rays.
    points = np.stack([rays * [[1.0], [2.0], [1.5], [3.0]], rays]) + sensor
    assert pixel_angle(points, sensor) == pytest.approx(0.002, abs=1e-12)
    mask = np.ones((2, 4), dtype=bool)
    mask[:, 1] = False  # pairs left: (2, 3) of each row, 0.010 twice
    assert pixel_angle(points, sensor, mask) == pytest.approx(0.010, abs=1e-12)
    mask = np.zeros((2, 4), dtype=bool)
    mask[0] = True
    mask[1, 2:] = True  # row 0: 0.002, 0.002, 0.010; row 1: 0.010 -> (0.002 + 0.010) / 2
    assert pixel_angle(points, sensor, mask) == pytest.approx(0.006, abs=1e-12)
    nan = points.copy()
    nan[~mask] = np.nan
    assert pixel_angle(nan, sensor) == pixel_angle(points, sensor, mask)
    assert pixel_angle(points, sensor, np.zeros((2, 4), dtype=bool)) == 1.0 / 525.0


def test_the_noise_scale_by_hand():
    # At 1.4 m the model's sigma is 3.1 mm. Heights of +-0.5 sigma around 1 mm (a plane a
    # little off): the median absolute deviation is 0.5, so the scale is 1.4826 * 0.5.
    distance = np.full(120, 1.4)
    heights = 0.001 + np.tile([-0.5, 0.5], 60) * 0.0031
    assert depth_noise_scale(heights, distance) == pytest.approx(0.7413, abs=1e-4)
    assert depth_noise_scale(heights * 4, distance) == 1.0  # never above the model
    assert depth_noise_scale(np.zeros(120), distance) == 0.25  # a noiseless table
    assert depth_noise_scale(heights[:99], distance[:99]) == 1.0  # too few to tell
    with pytest.raises(ValueError, match="noise_scale"):
        SegmentationParams(noise_scale=0.0)


def test_the_noise_of_a_large_table_is_measured_on_a_comb_of_it():
    """A table of 180,000 points is measured on every third of them: the scale is the one of
    all its points to within a percent, and points off the band or the rectangle count not."""
    from pqsr.segmentation.objects import NOISE_SAMPLE, table_noise_scale

    rng = np.random.default_rng(3)
    n = 180_000
    distance = rng.uniform(0.8, 1.6, n)
    heights = rng.normal(0.0, 0.6, n) * expected_depth_noise(distance)
    points = np.column_stack([rng.uniform(0, 1.0, n), rng.uniform(0, 0.8, n), heights])
    size = np.array([1.0, 0.8])
    assert n // NOISE_SAMPLE == 3
    every = depth_noise_scale(heights, distance)
    assert every == pytest.approx(0.6, rel=0.01)
    assert table_noise_scale(points, size, distance) == pytest.approx(every, rel=0.01)
    off = points.copy()
    off[: n // 2, 0] += 2.0  # half of them beyond the rectangle, and loud
    off[: n // 2, 2] *= 5.0
    assert table_noise_scale(off, size, distance) == pytest.approx(every, rel=0.015)


def _pad_frame(scale: float) -> tuple[PointCloud, np.ndarray]:
    """A table 1.4 m below a camera looking straight down (2 mm pixels), a 10 cm pad 6 mm
    thick on it, the depth noise ``scale`` times the model's; the cloud and the pad's
    pixels."""
    h = w = 240
    u, v = np.meshgrid(np.arange(w) - w / 2 + 0.5, np.arange(h) - h / 2 + 0.5)
    depth = np.full((h, w), 1.4)
    pad = (np.abs(u) < 25) & (np.abs(v) < 25)
    depth[pad] -= 0.006
    noise = np.random.default_rng(0).normal(0.0, 1.0, depth.shape)
    depth = depth + noise * scale * expected_depth_noise(depth)
    points = np.stack([u * 0.002 / 1.4 * depth, v * 0.002 / 1.4 * depth, depth], axis=-1)
    return PointCloud(points.reshape(-1, 3), None, np.arange(h * w), h * w, w, h), pad.ravel()


def test_a_quieter_sensor_is_measured_on_its_table_and_keeps_a_thin_pad():
    """Seen head on, the table's heights are its depth noise: half the model's measures
    about 0.5 (a little more: the pad's noisy feet are in the band). Three of its sigma,
    4.7 mm, leave the 6 mm pad over the table (the least height's 5 mm floor then counts);
    the model's own, 9.3 mm, hide it."""
    cloud, pad = _pad_frame(0.5)
    segmentation = segment_cloud(cloud)
    assert 0.48 < segmentation.params.noise_scale < 0.56
    assert segmentation.n_segments == 1
    found = segmentation.labels == 0
    assert np.all(pad[found]) and found.sum() > 0.5 * pad.sum()
    assert segment_cloud(cloud, SegmentationParams(noise_scale=1.0)).n_segments == 0
    noisy, _ = _pad_frame(1.0)  # as noisy as the model: measured so, and the pad is hidden
    measured = segment_cloud(noisy)
    assert measured.params.noise_scale == pytest.approx(1.0, abs=0.02)
    assert measured.n_segments == 0


def test_quaternion_matrix_undoes_matrix_quaternion():
    from pqsr.core.geometry import matrix_quaternion

    rng = np.random.default_rng(1)
    for _ in range(20):
        q, r = np.linalg.qr(rng.normal(size=(3, 3)))
        rotation = q * np.sign(np.diag(r))
        if np.linalg.det(rotation) < 0:
            rotation[:, 0] *= -1
        np.testing.assert_allclose(
            quaternion_matrix(matrix_quaternion(rotation)), rotation, atol=1e-9
        )


def test_the_rectangle_is_the_hulls_whatever_the_prefilter_keeps():
    rng = np.random.default_rng(2)
    for n in (10, 100, 5000):
        points = rng.normal(size=(n, 2)) * [2.0, 0.5] @ [[0.8, 0.6], [-0.6, 0.8]]
        hull = points[ConvexHull(points).vertices]
        for a, b in zip(minimum_area_rectangle(points), minimum_area_rectangle(hull), strict=True):
            np.testing.assert_allclose(a, b, atol=1e-12)


def _surface(height) -> tuple[np.ndarray, np.ndarray]:
    """A 2 mm grid of points z = height(x) seen from 1 m above: (h, w, 3) and normals."""
    x, y = np.meshgrid(np.arange(-40, 41) * 0.002, np.arange(-20, 21) * 0.002)
    points = np.stack([x, y, height(x)], axis=-1)
    slope = np.gradient(height(x), 0.002, axis=1)
    normals = np.stack([-slope, np.zeros_like(x), np.ones_like(x)], axis=-1)
    return points, normals / np.linalg.norm(normals, axis=-1, keepdims=True)


def test_a_valley_folds_and_a_ridge_does_not():
    """Two 45-degree slopes meeting at x = 0 turn the normal by 90 degrees: inwards in a
    valley (seen from above), outwards on a ridge. Only the valley's middle is a fold."""
    limit = np.full((41, 81), 0.01)
    concave, sharp = fold_pixels(*_surface(np.abs), limit, 5, np.deg2rad(40), np.deg2rad(120))
    columns = np.flatnonzero(concave.any(axis=0)) - 40
    assert columns.min() >= -5 and columns.max() <= 5 and concave[:, 40].all()
    assert not sharp.any()
    concave, sharp = fold_pixels(
        *_surface(lambda x: -np.abs(x)), limit, 5, np.deg2rad(40), np.deg2rad(120)
    )
    assert not concave.any() and not sharp.any()
    # A thin wall's rim (the normal turns by 180 degrees) is a sharp turn, not a fold.
    points, normals = _surface(lambda x: np.zeros_like(x))
    normals[:, 41:] *= -1
    concave, sharp = fold_pixels(points, normals, limit, 5, np.deg2rad(40), np.deg2rad(120))
    assert sharp[:, 40].all() and not concave[:, 40].any()


def _steps(height, offset=0.004, angle=40.0):
    """fold_pixels' steps alone on the surface z = height(x), from its own window centroids
    (radius 3), seen from 1 m above."""
    points, _ = _surface(height)
    mask = np.ones(points.shape[:2], dtype=bool)
    normals, centroids = grid_surface(points, mask, np.array([0.0, 0.0, 1.0]), 3)
    limit = np.full(mask.shape, 0.01)  # one surface: within 2 * 5 * 1 cm of each other
    never = np.pi  # no turn is a fold here: what is found is a step
    concave, _ = fold_pixels(
        points, np.moveaxis(normals, 0, -1), limit, 5, never, never,
        np.moveaxis(centroids, 0, -1), offset, np.deg2rad(angle),
    )  # fmt: skip
    return concave


def test_a_step_parts_parallel_faces_and_a_curve_does_not():
    """Two flat faces 1 cm apart (the fronts of two boxes side by side, one a little behind):
    the centroids 5 pixels to either side of the edge are 1 cm apart along the normal, so
    the pixels within 5 + 3 of it are on a step, and no others. A cylinder of 10 cm radius
    turns its normal by 11 degrees over the 2 cm between the centroids, and each centroid
    lies 2 mm off the other's tangent plane (0.02^2 / (2 * 0.1)), but their chord is square
    to the normals' bisector: no step, even at 1 mm. Nor is a flat face, whatever its
    tilt."""
    stepped = _steps(lambda x: np.where(x < 0, 0.0, 0.01))
    columns = np.flatnonzero(stepped[10:-10].any(axis=0)) - 40
    assert stepped[10:-10, 38:42].all() and columns.min() >= -8 and columns.max() <= 8
    assert not _steps(lambda x: np.where(x < 0, 0.0, 0.003)).any()  # under 4 mm
    assert not _steps(lambda x: np.sqrt(0.1**2 - x**2), offset=0.001).any()
    assert not _steps(lambda x: 0.5 * x).any()


def test_two_faces_6_mm_apart_are_two_objects_with_steps_and_one_without():
    """Two faces 6 mm apart: the depth jump between their neighbouring pixels is within the
    step limit at 1 m (4 pixel footprints of 2 mm plus 3 sqrt(2) sigma: 1.6 cm), and the
    windows across the edge tilt too little for a fold, so without steps they are one patch;
    6 mm is more than 2.5 sigma of the noise at 1 m (4.7 mm), so with steps they are two
    parts of equal size, and two objects. (From 7 mm on, the tilted windows fold.)"""
    from pqsr.segmentation.surfaces import grid_segments

    points, _ = _surface(lambda x: np.where(x < 0, 0.0, 0.006))
    mask = np.ones(points.shape[:2], dtype=bool)
    sensor = np.array([0.0, 0.0, 1.0])
    _, alone = grid_segments(points, mask, sensor)
    parts, objects = grid_segments(points, mask, sensor, step_noise=2.5)
    assert len(np.unique(alone)) == 1
    assert len(np.unique(parts)) == 2 and len(np.unique(objects)) == 2
    assert len(np.unique(objects[:, :35])) == 1 and len(np.unique(objects[:, 46:])) == 1
    with pytest.raises(ValueError, match="step_noise"):
        SegmentationParams(step_noise=0.0)
    with pytest.raises(ValueError, match="step_angle"):
        SegmentationParams(step_angle=np.pi)


def _rendered_desk():
    """A table with a box on a larger box, a mug with a handle and a box apart, ray-cast
    from a camera 0.9 m away through the simulator's Kinect V2 (1 mm noise), in the
    camera's optical frame. Returns the cloud and each point's object (-1: the table)."""
    from pqsr.sim.desks import HEIGHT, WIDTH, Primitive, camera_rays, look_at, ray_cast

    solids = [
        Primitive("box", (0.6, 0.4, -0.015), 0.0, (1.2, 0.8, 0.03), (150, 120, 90)),
        Primitive("box", (0.6, 0.45, 0.05), 0.2, (0.3, 0.2, 0.1), (200, 0, 0), 0),
        Primitive("box", (0.6, 0.45, 0.14), 0.2, (0.15, 0.1, 0.08), (0, 200, 0), 1),
        Primitive("cylinder", (0.3, 0.3, 0.05), 0.0, (0.04, 0.04, 0.1), (0, 0, 200), 2),
        Primitive("box", (0.35, 0.3, 0.05), 0.0, (0.03, 0.012, 0.06), (0, 0, 200), 2),
        Primitive("box", (0.92, 0.35, 0.04), -0.3, (0.12, 0.18, 0.08), (200, 200, 0), 3),
    ]
    camera = look_at([0.55, -0.35, 0.65], [0.6, 0.4, 0.0])
    directions = camera_rays(camera)
    distance, which, _ = ray_cast(solids, camera.position, directions)
    distance = distance + np.random.default_rng(0).normal(0, 0.001, distance.shape)
    with np.errstate(invalid="ignore"):
        points = directions * distance[:, None] @ camera.rotation  # camera frame
    finite = np.flatnonzero(np.isfinite(points).all(axis=1))
    owner = np.array([-1] + [s.owner for s in solids])[np.asarray(which) + 1]
    cloud = PointCloud(points[finite], None, finite, len(points), WIDTH, HEIGHT)
    return cloud, owner[finite], camera


def _composition(labels: np.ndarray, owner: np.ndarray) -> list[dict[int, int]]:
    """For each segment, how many of its points each object holds."""
    out = []
    for k in range(int(labels.max()) + 1):
        kinds, counts = np.unique(owner[labels == k], return_counts=True)
        out.append(dict(zip(kinds.tolist(), counts.tolist(), strict=True)))
    return out


def test_stacked_boxes_are_parted_and_a_mug_keeps_its_handle():
    cloud, owner, camera = _rendered_desk()
    segmentation = segment_cloud(cloud)  # up found: no --up for a camera-frame image
    table_up = camera.rotation.T @ [0.0, 0.0, 1.0]
    assert np.degrees(np.arccos(np.asarray(segmentation.params.up) @ table_up)) < 1.0
    objects = _composition(segmentation.labels, owner)
    assert len(objects) == 4
    for members in objects:  # each segment is almost all one object
        assert max(members.values()) >= 0.95 * sum(members.values())
    assert sorted(max(m, key=m.get) for m in objects) == [0, 1, 2, 3]
    parts = _composition(segmentation.parts, owner)
    assert len(parts) == 5  # the handle is a part of the mug's segment
    mug = next(m for m in objects if max(m, key=m.get) == 2)
    assert mug[2] >= 0.95 * np.sum(owner == 2)


def test_regions_hold_pixels_within_reach_and_leave_out_small_ones():
    from pqsr.segmentation.surfaces import _regions

    mask = np.zeros((40, 60), dtype=bool)
    mask[5:15, 5:15] = True  # 100 pixels
    mask[5:15, 23:33] = True  # 8 columns from the first: one group with it
    mask[5:15, 43:53] = True  # 10 from the second: a group of its own
    mask[30, 5:12] = True  # 7 pixels 15 rows below: too few, left out
    regions = _regions(mask, reach=8, least=50, pad=9)
    assert [int(inside.sum()) for _, inside in regions] == [200, 100]
    (rows, cols), inside = regions[0]
    assert (rows.start, rows.stop, cols.start, cols.stop) == (0, 24, 0, 42)  # pixels +- 9
    assert np.array_equal(mask[rows, cols] & inside, inside)
    assert _regions(mask, reach=8, least=201, pad=9) == []
    assert _regions(np.zeros((5, 5), dtype=bool), 8, 1, 9) == []


def test_segmenting_region_by_region_is_segmenting_the_whole_crop():
    """The rendered desk's four objects stand apart, so its pixels over the table fall in
    several regions; segmented region by region, each pixel gets the part and object it gets
    when the whole crop is segmented as one (up to the numbering)."""
    from pqsr.segmentation.surfaces import _region_segments, _regions, grid_segments, pixel_angle

    cloud, owner, _ = _rendered_desk()
    image = np.full((cloud.height * cloud.width, 3), np.nan)
    image[cloud.indices] = cloud.points
    image = image.reshape(cloud.height, cloud.width, 3)
    mask = np.zeros(cloud.height * cloud.width, dtype=bool)
    mask[cloud.indices[owner >= 0]] = True
    mask = mask.reshape(cloud.height, cloud.width)
    sensor = np.zeros(3)
    assert len(_regions(mask, 8, 50, 9)) >= 3
    parts, objects = grid_segments(image, mask, sensor)
    crop = np.where(mask[..., None], image, np.nan)
    angle = pixel_angle(crop, sensor)
    defaults = (3, 5, np.deg2rad(40.0), np.deg2rad(120.0), 50, 20, 0.25, None, None, None)
    whole_parts, whole_objects = _region_segments(
        crop, mask, sensor, angle, *defaults, np.deg2rad(40.0), 1.0
    )
    for by_region, whole in ((parts[mask], whole_parts), (objects[mask], whole_objects)):
        assert (by_region >= 0).tolist() == (whole >= 0).tolist()
        pairs = set(zip(by_region.tolist(), whole.tolist(), strict=True))
        assert len(pairs) == len({a for a, _ in pairs}) == len({b for _, b in pairs})
    assert len(np.unique(objects[mask & (objects >= 0)])) == 4


def test_the_rough_up_comes_from_how_the_sensor_was_held():
    points = np.zeros((4, 3))
    image = PointCloud(points, None, np.arange(4), 4, 2, 2)
    assert np.array_equal(rough_up(image, grid=True), OPTICAL_UP)
    assert rough_up(PointCloud.from_points(points), grid=False) is None
    turn = (np.cos(np.pi / 4), np.sin(np.pi / 4), 0.0, 0.0)  # 90 degrees about x
    held = PointCloud(points, None, np.arange(4), 4, 4, 1, None, (1.0, 2.0, 3.0), turn)
    np.testing.assert_allclose(rough_up(held, grid=False), [0, 0, -1], atol=1e-12)
    default = PointCloud(
        points, None, np.arange(4), 4, 4, 1, None, (1.0, 2.0, 3.0), (1.0, 0.0, 0.0, 0.0)
    )
    assert rough_up(default, grid=False) is None  # every file's default says nothing


def test_grid_segmentation_needs_an_image(desk):
    cloud, _ = desk
    with pytest.raises(SegmentationError, match="grid segmentation needs an organised cloud"):
        segment_cloud(cloud, SegmentationParams(grid=True))


def test_an_upside_down_world_without_a_sensor_is_read_by_where_the_objects_stand(desk):
    """Turned over (z down) with no sensor to face, the up is the side the boxes stand on."""
    cloud, _ = desk
    upright = segment_cloud(cloud)
    flip = np.diag([1.0, -1.0, -1.0])
    turned = segment_cloud(
        PointCloud(cloud.points @ flip.T, cloud.colours, cloud.indices, cloud.n_input, cloud.width)
    )
    np.testing.assert_allclose(flip @ np.asarray(turned.params.up), upright.params.up, atol=1e-3)
    assert turned.n_segments == upright.n_segments == 3


@pytest.mark.parametrize(
    ("number", "least", "objects"),
    [(3, 2, 2), (18, 3, 2), (22, 3, 3), (29, 3, 2), (36, 6, 2), (40, 5, 3)],
    ids=["boxes", "stacked", "three-stacked", "occluded", "cylinders", "pot-handles"],
)
def test_real_kinect_clouds_keep_their_parts(number, least, objects):
    """Regression on labelled learn clouds (no up given): the table within 1.5 cm, at least
    ``least`` labelled parts found among the parts and ``objects`` whole objects among the
    segments (IoU >= 0.5), as measured when the defaults were chosen."""
    from pqsr.io.clouds import read_cloud
    from pqsr.segmentation.scoring import read_point_labels, score_segmentation, whole_objects

    path = need(MOSD / f"learn{number}.pcd")
    cloud, labels = read_cloud(path), read_point_labels(path)
    segmentation = segment_cloud(cloud)
    points = cloud.file_points()
    plane = np.append(segmentation.plane.normal, segmentation.plane.offset)
    parts = [cloud.indices[segmentation.parts == k] for k in range(segmentation.parts.max() + 1)]
    score = score_segmentation(labels, parts, points, plane)
    assert score.table_distance < 0.015
    assert sum(p.found for p in score.parts) >= least
    segments = [cloud.indices[segmentation.labels == k] for k in range(segmentation.n_segments)]
    whole = score_segmentation(whole_objects(labels), segments)
    assert sum(p.found for p in whole.parts) >= objects


def test_objects_of_parts_by_hand():
    """Pixels 0-9 part 0, 10-11 part 1 (small), 12-21 part 2. Part 1 borders part 0 by two
    folded edges and part 2 by one: it joins part 0 only, never bridging 0 and 2."""
    from pqsr.segmentation.surfaces import _objects_of_parts

    part = np.array([0] * 10 + [1] * 2 + [2] * 10)
    i = np.array([9, 9, 11, 0])
    j = np.array([10, 11, 12, 1])  # the last edge lies inside part 0
    concave = np.zeros(22, dtype=bool)
    concave[[9, 10, 11, 12]] = True  # every border between parts is an inward fold
    objects = _objects_of_parts(part, i, j, concave, attach_fraction=0.25)
    assert objects[0] == objects[10] != objects[12]
    grey = np.array([[100.0, 100, 100], [110, 100, 100], [100, 100, 100]])
    red = np.array([[100.0, 100, 100], [250, 20, 20], [100, 100, 100]])
    assert _objects_of_parts(part, i, j, concave, 0.25, grey, 40.0)[10] == objects[0]
    assert len(set(_objects_of_parts(part, i, j, concave, 0.25, red, 40.0))) == 3
    # Not folded (a rim, or no fold): one object whatever the sizes.
    assert len(set(_objects_of_parts(part, i, j, np.zeros(22, bool), 0.25))) == 1


def test_regrowing_by_hand():
    """Nodes 0-9 on a path, 10-11 joined to nothing labelled: labels 7 at node 0 and 3 at
    node 6. Nodes 1-2 are one and two hops from 0, node 5 one from 6; 3 and 4 are three
    and two hops from 6 but 3 is three from 0 too, a tie, which the smaller label (3)
    takes; with two rings, 3 stays unlabelled; 10 and 11 are never reached."""
    from pqsr.segmentation.surfaces import _regrow

    patch = np.array([7, -1, -1, -1, -1, -1, 3, -1, -1, -1, -1, -1])
    i = np.array([0, 1, 2, 3, 4, 5, 6, 7, 8, 10])
    j = np.array([1, 2, 3, 4, 5, 6, 7, 8, 9, 11])
    expected = [7, 7, 7, 3, 3, 3, 3, 3, 3, 3, -1, -1]
    assert _regrow(patch, i, j, 20).tolist() == expected
    assert _regrow(patch, j, i, 20).tolist() == expected  # edges either way round
    assert _regrow(patch, i, j, 2).tolist() == [7, 7, 7, -1, 3, 3, 3, 3, 3, -1, -1, -1]
    assert _regrow(np.full(3, -1), i[:2], j[:2], 5).tolist() == [-1, -1, -1]
    assert _regrow(patch, i, j, 20)[6] == 3 and patch[1] == -1  # the input is left as it was


def test_objects_of_parts_attach_through_an_attached_part():
    """A monitor: panel (part 0, pixels 0-19), neck (part 1, 20-21), base (part 2, 22-25),
    every border an inward fold. The neck (2 pixels) is under a quarter of both neighbours and
    borders the panel most (two edges to one): it joins the panel. The base borders only the
    neck, which is smaller than it, so among parts it stays alone; but against the panel and
    neck together (22 pixels) its 4 are under a quarter (5.5), so it joins them: one object.
    A base of 6 pixels (over 5.5) stays an object of its own. A base of another colour joins
    too: it borders no larger part, so the colour test, which keeps a small object apart from
    a larger one it stands against, does not rule on it (a small part of another colour that
    borders larger ones stays apart: ``test_objects_of_parts_by_hand``'s red part)."""
    from pqsr.segmentation.surfaces import _objects_of_parts

    def monitor(base: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        part = np.array([0] * 20 + [1] * 2 + [2] * base)
        i = np.array([19, 18, 21, 0])
        j = np.array([20, 21, 22, 1])  # panel-neck twice, neck-base once, one inside the panel
        concave = np.zeros(len(part), dtype=bool)
        concave[[18, 19, 20, 21, 22]] = True
        return part, i, j, concave

    objects = _objects_of_parts(*monitor(4), attach_fraction=0.25)
    assert len(set(objects)) == 1
    objects = _objects_of_parts(*monitor(6), attach_fraction=0.25)
    assert objects[0] == objects[20] != objects[22]
    grey = np.array([[100.0, 100, 100], [100, 100, 100], [100, 100, 100]])
    blue = np.array([[100.0, 100, 100], [100, 100, 100], [20, 20, 250]])
    assert len(set(_objects_of_parts(*monitor(4), 0.25, grey, 40.0))) == 1
    assert len(set(_objects_of_parts(*monitor(4), 0.25, blue, 40.0))) == 1
    objects = _objects_of_parts(*monitor(6), 0.25, grey, 40.0)
    assert objects[0] == objects[20] != objects[22]


def test_preemptive_scoring_keeps_the_plane_most_points_lie_on():
    from pqsr.segmentation.plane import PREVIEW_KEPT, _best_hypothesis, _inlier_counts

    rng = np.random.default_rng(4)
    on_plane = np.column_stack([rng.uniform(-1, 1, (2000, 2)), rng.normal(0, 0.002, 2000)])
    clutter = rng.uniform(-1, 1, (2000, 3))
    sample = np.vstack([on_plane, clutter])[rng.permutation(4000)]
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    offsets = rng.uniform(-0.5, 0.5, 300)
    normals[137], offsets[137] = [0.0, 0.0, 1.0], 0.0  # the table
    counts = _inlier_counts(sample, normals, offsets, 0.01)
    assert counts[137] == counts.max() and counts[137] > 1900
    assert _best_hypothesis(sample, normals, offsets, 0.01) == 137
    # Few hypotheses are all scored on the whole sample.
    few = slice(130, 130 + PREVIEW_KEPT)
    assert _best_hypothesis(sample, normals[few], offsets[few], 0.01) == 7
    # The counts are the points within the threshold, by hand for one plane.
    expected = np.sum(np.abs(sample @ normals[5] + offsets[5]) < 0.01)
    assert counts[5] == expected
