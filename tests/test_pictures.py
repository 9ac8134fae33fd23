"""What each picture says is there to read: no empty legend entry, markers that match the ids
they stand for and do not cover each other, titles clear of the colour bar, labels readable on
every colour of the map. The figures are caught as drawn, before they are saved."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import synthetic_desks

import pqsr
import pqsr.report.plots as plots
from pqsr.core.scene import Scene, SceneObject, default_viewpoint
from pqsr.perception.segmented_cloud import TopView
from pqsr.report.plots import _marker_numbers, _spread, segmentation_figure


@pytest.fixture
def drawn(monkeypatch):
    """The figures the plotting functions make, kept open for inspection."""
    figures = []

    def keep(figure, path):
        figures.append(figure)
        return path

    monkeypatch.setattr(plots, "_save", keep)
    yield figures
    import matplotlib.pyplot as plt

    for figure in figures:
        plt.close(figure)


def _texts(figure) -> list[str]:
    return [t.get_text() for ax in figure.axes for t in ax.texts]


def _segments(n: int, close: bool = False) -> Scene:
    table = SceneObject("table", "Table", [0.6, 0.4, 0.0], np.eye(3), [1.2, 0.8, 0.0])
    objects = [
        SceneObject(
            f"segment_{k}",
            None,
            [0.5 + (0.005 if close else 0.12) * k, 0.4, 0.05],
            np.eye(3),
            [0.1, 0.08, 0.1],
        )
        for k in range(n)
    ]
    return Scene("desk", (table, *objects), default_viewpoint())


def test_a_segment_picture_numbers_segments_by_their_ids_and_says_what_each_is(drawn):
    scene = _segments(4)
    view = TopView(np.zeros((0, 2)), np.zeros(0, dtype=int))
    plots.plot_scene(segmentation_figure(scene, view), "s.png")
    texts = _texts(drawn[0])
    markers = [t for t in texts if t.isdigit()]
    assert sorted(markers) == ["0", "1", "2", "3"]  # segment_0 is 0, as its id says
    legend = [t for t in texts if t[:1].isdigit() and "segment_" in t]
    assert legend[0] == "0. segment_0: 0.10 x 0.08 x 0.10 m"
    assert all(not t.rstrip().endswith(":") for t in texts)  # no entry with nothing after it


def test_markers_of_boxes_close_together_do_not_cover_each_other(drawn):
    scene = _segments(5, close=True)  # five boxes within 2 cm
    plots.plot_scene(segmentation_figure(scene, TopView(np.zeros((0, 2)), np.zeros(0))), "s.png")
    ax = drawn[0].axes[0]
    spots = np.array([t.get_position() for t in ax.texts if t.get_text().isdigit()])
    gap = np.min([np.linalg.norm(a - b) for i, a in enumerate(spots) for b in spots[i + 1 :]])
    assert gap > 0.04  # 0.045 of the 1.3 m drawn, less the rounds' rounding
    pushed = _spread(np.zeros((3, 2)), 1.0)  # all on one spot: parted all the same
    assert np.min(np.linalg.norm(pushed[:, None] - pushed[None], axis=2) + np.eye(3) * 9) > 0.9


def test_marker_numbers_follow_ids_only_where_ids_are_numbered():
    assert _marker_numbers(["segment_0", "segment_7"]) == ["0", "7"]
    assert _marker_numbers(["Mug", "Keyboard_1"]) == ["1", "2"]
    assert _marker_numbers(["a_1", "b_1"]) == ["1", "2"]  # repeated numbers would mislead


def test_a_field_title_stays_clear_of_its_colour_bar_and_the_viewer_reads_on_any_cell(drawn):
    kb = pqsr.SpatialKnowledge().fit(synthetic_desks(2, 2))
    title = "learned: a Keyboard at the origin, evidence for Mouse (all relations)"
    plots.plot_field(kb.field_grid("rightOf", "Keyboard", "Mouse"), "f.png", title, "logit")
    ax = drawn[0].axes[0]
    assert all(len(line) <= 52 for line in ax.get_title().split("\n"))
    assert ax.get_title().replace("\n", " ") == title
    viewer = next(t for t in ax.texts if t.get_text() == "viewer")
    assert viewer.get_color() == "black" and viewer.get_path_effects()  # outlined in white


def test_search_map_peaks_are_readable_and_never_under_the_true_position(drawn):
    scenes = synthetic_desks(3, 2)
    model = pqsr.make_model("paper").fit([pqsr.BoxObserver()(s) for s in scenes])
    scene = scenes[0]
    mug = next(o for o in scene.objects if o.label == "Mug")
    found = model.where(scene.replace(objects=[o for o in scene.objects if o is not mug]), "Mug")
    plots.plot_search_map(found, scene, "m.png", truth=mug.centre[:2])
    ax = drawn[0].axes[0]
    peaks = [t for t in ax.texts if t.get_text() in ("1", "2", "3")]
    assert len(peaks) == 3
    for peak in peaks:
        assert peak.get_color() == "black" and peak.get_bbox_patch().get_facecolor()[:3] == (
            1,
            1,
            1,
        )
    truth = next(line for line in ax.lines if line.get_label() == "true position")
    assert truth.get_markerfacecolor() == "none" and truth.get_zorder() < peaks[0].get_zorder()


def test_a_report_folder_keeps_only_this_reports_pictures(tmp_path):
    """A rerun with other models or fewer changed scenes leaves no picture of other results
    beside its own; files that are not the report's are left alone."""
    from pqsr.report.evaluation_report import write_png_report
    from pqsr.report.figures import ReportFigures

    (tmp_path / "field_metric_Keyboard_Mug.png").write_bytes(b"old")
    (tmp_path / "scene_3.png").write_bytes(b"old")
    (tmp_path / "my_notes.png").write_bytes(b"mine")
    table = np.full((2, 2), 0.5)
    figures = ReportFigures(("Mug", "Cup"), {"paper": (table, table, ("t2", "t3"))}, {}, {}, [])
    written = write_png_report(tmp_path, figures)
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "my_notes.png",
        "pictures.json",  # what each picture was drawn from (pqsr.report.picture_cache)
        "tables_paper.png",
    ]
    assert [p.name for p in written["tables:paper"]] == ["tables_paper.png"]


def _counting_draw(calls):
    def draw(values, path):
        calls.append(path.name)
        from pqsr.io.atomic import write_bytes_atomic

        write_bytes_atomic(path, np.asarray(values, dtype=float).tobytes())
        return path

    return draw


def test_a_picture_is_drawn_again_only_when_what_it_shows_or_its_file_changed(tmp_path):
    from pqsr.report.picture_cache import RECORD, PictureCache

    calls: list[str] = []
    draw = _counting_draw(calls)

    def run(values, name="a.png"):
        cache = PictureCache(tmp_path)
        path = cache.picture(draw, name, values)
        cache.save()
        return path, cache.drawn

    path, drawn = run([1.0, 2.0])
    assert drawn == ["a.png"] and path.read_bytes() == np.array([1.0, 2.0]).tobytes()
    assert run([1.0, 2.0])[1] == []  # the same data: kept
    assert run([1.0, 3.0])[1] == ["a.png"]  # other data: drawn
    assert path.read_bytes() == np.array([1.0, 3.0]).tobytes()
    path.write_bytes(b"edited")
    assert run([1.0, 3.0])[1] == ["a.png"]  # the file changed since: drawn again
    path.unlink()
    assert run([1.0, 3.0])[1] == ["a.png"] and path.exists()  # gone: drawn again
    assert run([1.0, 3.0], "b.png")[1] == ["b.png"]  # another name is another picture
    assert run([1.0, 3.0])[1] == ["a.png"]  # the record holds this time's pictures only
    for damaged in (b"{", b"[]", b'{"pictures": 3}', b'{"pictures": {"a.png": 1}}'):
        (tmp_path / RECORD).write_bytes(damaged)
        assert run([1.0, 3.0])[1] == ["a.png"]  # no record to trust: drawn, no error
    assert run([1.0, 3.0])[1] == []


def test_pictures_that_cannot_be_keyed_are_always_drawn_and_a_failed_report_writes_none(tmp_path):
    from pqsr.io.atomic import all_or_none
    from pqsr.report.picture_cache import RECORD, PictureCache, picture_key

    calls: list[str] = []
    draw = _counting_draw(calls)
    assert picture_key(draw, lambda: 0) is None  # a lambda does not pickle
    assert picture_key(draw, [1.0]) == picture_key(draw, [1.0]) != picture_key(draw, [2.0])
    assert picture_key(draw, [1.0]) != picture_key(draw, [1.0], extra=1)  # options count
    with pytest.raises(RuntimeError), all_or_none():
        cache = PictureCache(tmp_path)
        cache.picture(draw, "a.png", [1.0])
        cache.save()
        raise RuntimeError("the page failed")
    assert list(tmp_path.iterdir()) == []  # neither the picture nor its record
    with all_or_none():  # inside a block the record gets the digest of the bytes to come
        cache = PictureCache(tmp_path)
        cache.picture(draw, "a.png", [1.0])
        cache.save()
    assert (tmp_path / RECORD).exists() and PictureCache(tmp_path).picture(
        draw, "a.png", [1.0]
    ).read_bytes() == np.array([1.0]).tobytes()
    assert calls == ["a.png", "a.png"]  # the last one kept
