"""Simulated crowded tabletops (pqsr.sim.crowded): the database's label convention, objects
touching and stacked, the same table for the same seed, and the segmentation scored on one."""

from __future__ import annotations

import numpy as np
import pytest

from pqsr.io.clouds import PointCloud
from pqsr.segmentation.objects import segment_cloud
from pqsr.segmentation.scoring import score_segmentation, whole_objects
from pqsr.sim.crowded import HEIGHT, WIDTH, crowded_table


@pytest.fixture(scope="module")
def frame():
    return crowded_table(4)


def test_labels_follow_the_database_convention(frame):
    labels = frame.labels
    assert labels.shape == (HEIGHT * WIDTH,) and frame.points.shape == (HEIGHT * WIDTH, 3)
    assert set(np.unique(labels[labels < 20]).tolist()) <= {0, 1}
    objects = np.unique(labels[labels >= 20] // 10)
    assert objects.min() >= 2 and objects.max() <= frame.n_objects + 1
    assert np.sum(labels == 1) > 10_000  # the table
    # A mug is two parts of one object: its body (p = 0) and its handle (p = 1).
    mugs = [k for k, kind in enumerate(frame.kinds) if kind == "mug"]
    assert mugs and any(np.any(labels == 10 * (k + 2) + 1) for k in mugs)
    # Points without a return are NaN and labelled 0.
    missing = ~np.all(np.isfinite(frame.points), axis=1)
    assert missing.any() and np.all(labels[missing] == 0)


def test_a_crowded_table_is_crowded(frame):
    assert 10 <= frame.n_objects <= 20 and len(frame.kinds) == frame.n_objects
    assert frame.touching >= frame.n_objects // 2
    assert frame.stacked + frame.touching < frame.n_objects  # the first stands alone


def test_the_same_seed_makes_the_same_table():
    a, b = crowded_table(7, n_objects=4), crowded_table(7, n_objects=4)
    np.testing.assert_array_equal(a.labels, b.labels)
    np.testing.assert_array_equal(a.points, b.points)
    assert a.n_objects == 4 and not np.array_equal(a.labels, crowded_table(8, 4).labels)
    with pytest.raises(ValueError, match="at least 1"):
        crowded_table(0, n_objects=0)


def test_the_segmentation_finds_most_objects_of_a_crowded_table(frame):
    finite = np.flatnonzero(np.all(np.isfinite(frame.points), axis=1))
    cloud = PointCloud(
        frame.points[finite], frame.colours[finite], finite, WIDTH * HEIGHT, WIDTH, HEIGHT
    )
    found = segment_cloud(cloud)
    segments = [cloud.indices[found.labels == k] for k in range(found.n_segments)]
    plane = np.append(found.plane.normal, found.plane.offset)
    score = score_segmentation(whole_objects(frame.labels), segments, frame.points, plane)
    assert score.table_distance < 0.01
    assert np.mean([p.found for p in score.parts]) >= 0.7
