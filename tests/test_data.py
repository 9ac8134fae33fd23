"""``pqsr data``: the public data sets listed with their sources and terms, a folder checked
file by file, and fetching that resumes, stays within the recorded sizes and verifies every
checksum; tested against local mirrors (a ``file://`` folder, an HTTP server on the loopback
address), never the network."""

from __future__ import annotations

import functools
import hashlib
import http.server
import threading
from pathlib import Path

import pytest
from conftest import DATA, need
from typer.testing import CliRunner

import pqsr.io.datasets as datasets
from pqsr.cli import app
from pqsr.io.datasets import DataFile, DataSet, check_folder, data_sets
from pqsr.io.download import fetch

runner = CliRunner()


def test_every_data_set_is_listed_with_its_source_terms_and_layout():
    done = runner.invoke(app, ["data"])
    assert done.exit_code == 0, done.output
    for data_set in data_sets().values():
        assert f"{data_set.name}: {data_set.title}" in done.output
        assert data_set.citation in done.output and data_set.terms in done.output
        assert f"DIR/{data_set.name}/" in done.output
        assert data_set.source is None or "@" not in data_set.source
        if data_set.source:  # a stable location: a repository pinned at a commit
            assert len(data_set.source.rstrip("/").rsplit("/", 1)[-1]) == 40
            assert all(f.remote for f in data_set.files)
    assert {"kth3d_total", "kth_annotation_tool", "mosd"} <= set(data_sets())


def test_the_recorded_files_are_the_ones_the_figures_were_measured_on():
    """Every file of the registry checked against the development machine's data."""
    need(DATA)
    checks = check_folder(DATA)
    assert all(c.complete for c in checks), [
        (c.data_set.name, c.changed, c.missing) for c in checks
    ]
    done = runner.invoke(app, ["data", "check", str(DATA)])
    assert done.exit_code == 0, done.output
    assert "mosd: complete, 45 files as recorded" in done.output
    assert f"pqsr train {DATA}/kth3d_total/scenes.json --out kth.json" in done.output


def _small(tmp_path: Path, name: str = "small") -> tuple[DataSet, Path]:
    """A data set of two files, published in a mirror folder at their remote paths."""
    mirror = tmp_path / "mirror"
    contents = {"a.bin": bytes(range(256)) * 40, "sub/b.txt": b"hello, desk\n" * 3}
    files = []
    for path, data in contents.items():
        remote = f"pub/{path}"
        (mirror / remote).parent.mkdir(parents=True, exist_ok=True)
        (mirror / remote).write_bytes(data)
        files.append(DataFile(path, remote, len(data), hashlib.sha256(data).hexdigest()))
    data_set = DataSet(
        name,
        "A small set",
        "Nobody, 2026",
        "https://example.org",
        "free",
        mirror.as_uri() + "/",
        "",
        tuple(files),
        ("pqsr segment {dir}/small/a.bin",),
        (),
    )
    return data_set, mirror


@pytest.fixture
def small(tmp_path, monkeypatch):
    data_set, mirror = _small(tmp_path)
    monkeypatch.setattr(datasets, "data_sets", lambda: {data_set.name: data_set})
    return data_set, mirror


def test_get_fetches_from_a_mirror_and_check_then_finds_the_set(tmp_path, small):
    assert small[0].name == "small"
    to = tmp_path / "data"
    done = runner.invoke(app, ["data", "get", "small", "--to", str(to)])
    assert done.exit_code == 0, done.output
    assert "small: 2 files in" in done.output
    assert (to / "small" / "sub" / "b.txt").read_bytes() == b"hello, desk\n" * 3
    assert not list(to.rglob("*.part"))
    checked = runner.invoke(app, ["data", "check", str(to)])
    assert "small: complete, 2 files as recorded" in checked.output
    assert f"pqsr segment {to}/small/a.bin" in checked.output
    (to / "small" / "a.bin").write_bytes(b"other")
    checked = runner.invoke(app, ["data", "check", str(to)])
    assert "small: 1 of 2 files as recorded" in checked.output
    assert "changed (another SHA-256): small/a.bin" in checked.output
    assert "These commands will run" not in checked.output


def test_an_interrupted_fetch_resumes_where_it_stopped(tmp_path, small):
    data_set, mirror = small
    to = tmp_path / "data"
    whole = (mirror / "pub" / "a.bin").read_bytes()
    part = to / "small" / "a.bin.part"
    part.parent.mkdir(parents=True)
    part.write_bytes(whole[:1000])  # what an interrupted run left
    steps: list[int] = []
    fetch(data_set, to, progress=steps.append)
    assert (to / "small" / "a.bin").read_bytes() == whole
    assert sum(steps) == len(whole) - 1000 + 36  # only the rest of a.bin, and all of b.txt
    steps.clear()
    fetch(data_set, to, progress=steps.append)  # in place with its checksum: nothing fetched
    assert steps == []


def test_a_source_of_other_bytes_or_more_bytes_is_refused_and_leaves_nothing(tmp_path, small):
    mirror = small[1]
    to = tmp_path / "data"
    (mirror / "pub" / "sub" / "b.txt").write_bytes(b"hello, DESK\n" * 3)  # same size
    done = runner.invoke(app, ["data", "get", "small", "--to", str(to)])
    assert done.exit_code == 2
    assert "its SHA-256 differs" in done.output and "b.txt" in done.output
    (mirror / "pub" / "sub" / "b.txt").write_bytes(b"x" * 10**6)  # more than recorded
    done = runner.invoke(app, ["data", "get", "small", "--to", str(to)])
    assert done.exit_code == 2 and "sends more than the 36 bytes recorded" in done.output
    assert not (to / "small" / "sub" / "b.txt").exists()
    assert not list(to.rglob("*.part"))


def test_unknown_names_and_sets_without_a_source_are_refused_before_any_fetch(tmp_path):
    done = runner.invoke(app, ["data", "get", "mosd", "nope", "--to", str(tmp_path / "d")])
    assert done.exit_code == 2
    assert "error: NAME: no data set 'nope'; there are kth3d_total" in done.output
    assert not (tmp_path / "d").exists()
    done = runner.invoke(app, ["data", "get", "kth3d_total", "--to", str(tmp_path / "d")])
    assert done.exit_code == 2 and "no stable location" in done.output
    assert "strands.pdc.kth.se" in done.output
    ftp = runner.invoke(
        app, ["data", "get", "mosd", "--to", str(tmp_path / "d"), "--source", "ftp://x/"]
    )
    assert ftp.exit_code == 2 and ftp.output.startswith("error: --source: must be an https://")
    missing = runner.invoke(app, ["data", "check", str(tmp_path / "nowhere")])
    assert missing.exit_code == 2 and "is not a folder" in missing.output


def test_get_over_http_on_the_loopback_address(tmp_path, small):
    mirror = small[1]

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *args: object) -> None:  # no request lines on the test's stderr
            pass

    handler = functools.partial(Quiet, directory=str(mirror))
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        source = f"http://127.0.0.1:{server.server_address[1]}/"
        to = tmp_path / "data"
        part = to / "small" / "a.bin.part"
        part.parent.mkdir(parents=True)
        part.write_bytes(b"junk" * 10)  # this server ignores ranges: taken from the start
        done = runner.invoke(app, ["data", "get", "small", "--to", str(to), "--source", source])
        assert done.exit_code == 0, done.output
        assert check_folder(to)[0].complete
        gone = runner.invoke(
            app, ["data", "get", "small", "--to", str(tmp_path / "e"), "--source", source + "x/"]
        )
        assert gone.exit_code == 2 and "could not fetch" in gone.output
    finally:
        server.shutdown()


def test_a_real_data_set_from_a_local_mirror(tmp_path):
    """The registry's own remote paths and checksums: a mirror laid out as the authors'
    repository, built from the development machine's data."""
    need(DATA / "kth_annotation_tool")
    data_set = data_sets()["kth_annotation_tool"]
    mirror = tmp_path / "mirror"
    for data_file in data_set.files:
        assert data_file.remote is not None
        (mirror / data_file.remote).parent.mkdir(parents=True, exist_ok=True)
        (mirror / data_file.remote).symlink_to(DATA / data_set.name / data_file.path)
    to = tmp_path / "data"
    done = runner.invoke(
        app, ["data", "get", data_set.name, "--to", str(to), "--source", mirror.as_uri()]
    )
    assert done.exit_code == 0, done.output
    assert next(c for c in check_folder(to) if c.data_set is data_set).complete
