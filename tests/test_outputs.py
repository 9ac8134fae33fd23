"""The output module's promises, as properties: what a write replaces, keeps and never touches."""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from pqsr.errors import DataFileError
from pqsr.io.atomic import all_or_none, check_outputs, read_back, write_bytes_atomic

modes = st.sampled_from([0o600, 0o640, 0o644, 0o664, 0o400, 0o755])
contents = st.binary(max_size=2000)


def _listing(folder: Path) -> dict[str, tuple[bytes, int, bool]]:
    """Every entry of a folder: content, permission bits, whether it is a link."""
    out = {}
    for entry in sorted(folder.iterdir()):
        data = entry.read_bytes() if entry.exists() else b""
        out[entry.name] = (data, stat.S_IMODE(os.lstat(entry).st_mode), entry.is_symlink())
    return out


@settings(max_examples=150)
@given(old=contents, new=contents, mode=modes, through_link=st.booleans(), exists=st.booleans())
def test_a_write_replaces_only_its_target_and_keeps_its_mode(old, new, mode, through_link, exists):
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        (folder / "input.json").write_bytes(b"the user's input")
        target = folder / "out.bin"
        if exists:
            target.write_bytes(old)
            target.chmod(mode)
        path = target
        if through_link:
            path = folder / "link.bin"
            path.symlink_to(target)
        before = _listing(folder)
        write_bytes_atomic(path, new)
        after = _listing(folder)
        assert target.read_bytes() == new
        if exists:
            assert stat.S_IMODE(target.stat().st_mode) == mode
        if through_link:
            assert path.is_symlink() and os.readlink(path) == str(target)
        changed = {k for k in after if before.get(k) != after[k]}
        assert changed <= {"out.bin", "link.bin"}  # the input untouched; no temporary left
        assert set(after) == set(before) | {"out.bin"}


@settings(max_examples=100)
@given(
    olds=st.lists(st.one_of(st.none(), contents), min_size=1, max_size=4),
    failing=st.integers(0, 4),
    mode=modes,
)
def test_a_block_that_fails_leaves_every_output_as_it_was(olds, failing, mode):
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        for number, old in enumerate(olds):
            if old is not None:
                (folder / f"out{number}").write_bytes(old)
                (folder / f"out{number}").chmod(mode)
        before = _listing(folder)
        with pytest.raises(RuntimeError):
            with all_or_none():
                for number in range(len(olds)):
                    if number == failing:
                        raise RuntimeError("an output failed")
                    write_bytes_atomic(folder / f"out{number}", b"new %d" % number)
                    assert read_back(folder / f"out{number}") == b"new %d" % number
                raise RuntimeError("a later step failed")
        assert _listing(folder) == before


def test_a_block_writes_all_its_outputs_at_its_end(tmp_path):
    first, second = tmp_path / "a.json", tmp_path / "b.json"
    first.write_text("old")
    with all_or_none():
        write_bytes_atomic(first, b"new a")
        with all_or_none():  # an inner block joins the outer one
            write_bytes_atomic(second, b"new b")
        assert first.read_text() == "old" and not second.exists()
    assert first.read_text() == "new a" and second.read_text() == "new b"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json", "b.json"]


def test_a_special_file_that_cannot_be_written_stops_the_regular_ones(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    regular = tmp_path / "out.json"
    regular.write_text("old")
    with pytest.raises(DataFileError, match="a FIFO with no reader"):
        with all_or_none():
            write_bytes_atomic(regular, b"new")
            write_bytes_atomic(fifo, b"streamed")
    assert regular.read_text() == "old" and stat.S_ISFIFO(os.stat(fifo).st_mode)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["fifo", "out.json"]
    write_bytes_atomic("/dev/null", b"x")
    assert stat.S_ISCHR(os.stat("/dev/null").st_mode)


@settings(max_examples=60)
@given(spelling=st.sampled_from(["same", "dot", "link", "hardlink", "absolute"]))
def test_an_output_that_is_an_input_is_refused_however_it_is_spelt(spelling):
    with tempfile.TemporaryDirectory() as name:
        folder = Path(name)
        source = folder / "scenes.json"
        source.write_text("[]")
        output = {
            "same": source,
            "dot": folder / "." / "scenes.json",
            "link": folder / "link.json",
            "hardlink": folder / "hard.json",
            "absolute": Path(os.path.abspath(source)),
        }[spelling]
        if spelling == "link":
            output.symlink_to(source)
        if spelling == "hardlink":
            os.link(source, output)
        with pytest.raises(DataFileError, match="is also an input"):
            check_outputs([output], [source])
        assert source.read_text() == "[]"


def test_segment_writes_its_json_and_picture_or_neither(tmp_path):
    from cloudgen import desk_cloud
    from typer.testing import CliRunner

    from pqsr.cli import app
    from pqsr.io.clouds import write_pcd

    cloud, _ = desk_cloud(0)
    write_pcd(tmp_path / "desk.pcd", cloud)
    (tmp_path / "s.json").write_text("the old segments")
    fifo = tmp_path / "picture.png"
    os.mkfifo(fifo)  # accepted before the work, fails when written: no reader
    arguments = ["segment", str(tmp_path / "desk.pcd"), "--json", str(tmp_path / "s.json")]
    result = CliRunner().invoke(app, [*arguments, "--png", str(fifo)])
    assert result.exit_code == 2 and "a FIFO with no reader" in result.output
    assert (tmp_path / "s.json").read_text() == "the old segments"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["desk.pcd", "picture.png", "s.json"]


def test_a_temporary_file_of_a_killed_writer_is_removed_by_the_next_write(tmp_path):
    import subprocess
    import sys

    gone = subprocess.run(
        [sys.executable, "-c", "import os; print(os.getpid())"],
        capture_output=True,
        text=True,
        check=True,
    )
    orphan = tmp_path / f".out.json.{gone.stdout.strip()}.abcd1234.tmp"
    orphan.write_bytes(b"half of a file")
    live = tmp_path / f".out.json.{os.getppid()}.efgh5678.tmp"  # a writer still running
    live.write_bytes(b"being written")
    other = tmp_path / ".notes.txt.1.tmp"
    other.write_bytes(b"not ours")
    write_bytes_atomic(tmp_path / "out.json", b"{}")
    assert not orphan.exists() and live.exists() and other.exists()
    assert (tmp_path / "out.json").read_bytes() == b"{}"
