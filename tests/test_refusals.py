"""Refusals a user reads: each is one line ``error: <option or file>: <problem>``, naming the
option typed (not the library's keyword), from the parser as from pqsr; errors cross worker
processes whole; sizes an option implies are checked against the memory and disk at hand."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys

import pytest
from conftest import synthetic_desks
from test_evaluation import write_bundle

from pqsr.core.memory import disk_at_hand, memory_at_hand, refuse_beyond
from pqsr.errors import DataFileError, ParameterError
from pqsr.io.bags import FrameError


def pqsr(*args: object) -> subprocess.CompletedProcess[str]:
    """The console script as a user runs it (its entry point, not the test runner's)."""
    return subprocess.run(
        [sys.executable, "-m", "pqsr", *map(str, args)], capture_output=True, text=True
    )


@pytest.fixture(scope="module")
def bundle(tmp_path_factory):
    return write_bundle(tmp_path_factory.mktemp("refusals") / "b.json", synthetic_desks(3, 1))


@pytest.mark.parametrize(
    ("arguments", "line"),
    [
        (["--seed", "x"], "error: --seed: "),  # the parser's refusal, one line like ours
        (["--bogus", "1"], "error: --bogus: no such option (see '"),
        (["--noise", "1e300"], "error: --noise: must be a standard deviation of 0 to 1 m"),
        (["--seed", "-1"], "error: --seed: must be 0 or more; got -1"),
        (["--min-count", "1000"], "error: --min-count: 1000 leaves 0 of the 6 classes"),
        (["--unknown-quantile", "2"], "error: --unknown-quantile: must be a number in [0, 1)"),
        (["--model", "nope"], "error: --model: unknown model 'nope'"),
    ],
)
def test_a_refused_option_is_one_line_naming_it(bundle, arguments, line):
    done = pqsr("evaluate", bundle, "--model", "paper", *arguments)
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith(line), done.stderr
    assert len(done.stderr.strip().splitlines()) == 1, done.stderr


def test_a_library_keyword_is_named_as_the_commands_option(tmp_path, bundle):
    model = tmp_path / "m.json"
    assert pqsr("train", bundle, "--model", "paper", "--out", model).returncode == 0
    where = pqsr(
        "where",
        bundle,
        "--scene-id",
        "Desk0_Table_0",
        "--model",
        model,
        "--class",
        "Cup",
        "--json",
        tmp_path / "w.json",
    )  # the library's class_name is the command's --class
    assert where.returncode == 2
    assert where.stderr.startswith("error: --class: unknown class 'Cup'; known: Table,")
    missing = pqsr("calibrate", bundle)  # a missing required option, from the parser
    assert missing.returncode == 2 and missing.stderr.startswith("error: --model: missing")


def test_parameter_error_reads_as_its_keyword_in_python():
    error = ParameterError("min_table_area", "must be positive; got 0")
    assert str(error) == "min_table_area must be positive; got 0"
    assert isinstance(error, ValueError)


@pytest.mark.parametrize(
    "error",
    [
        DataFileError("a.pcd", "truncated"),
        ParameterError("noise", "must be finite"),
        FrameError("b.bag", "no points", 7),
    ],
)
def test_errors_cross_a_process_boundary_whole(error):
    """A worker's error is pickled to the parent; rebuilding it by calling the class with its
    one message broke the pool (BrokenProcessPool instead of the one line)."""
    again = pickle.loads(pickle.dumps(error))
    assert type(again) is type(error)
    assert str(again) == str(error)
    assert again.__dict__ == error.__dict__


def test_a_workers_parameter_error_reaches_the_user(bundle):
    done = pqsr("evaluate", bundle, "--model", "paper", "--workers", "2", "--noise", "nan")
    assert done.returncode == 2, done.stderr
    assert done.stderr.startswith("error: --noise: must be a standard deviation of 0 to 1 m")


def test_sizes_are_checked_against_what_is_at_hand(tmp_path):
    assert 0 < memory_at_hand() and 0 < disk_at_hand(tmp_path / "not" / "yet")
    refuse_beyond("scenes", "2 scenes", 10, 10, "disk")  # fits exactly
    with pytest.raises(ParameterError, match=r"^scenes 2 scenes need about 1.0 kB, more than"):
        refuse_beyond("scenes", "2 scenes", 1000, 10, "disk")


def test_memory_at_hand_sees_the_address_space_limit():
    code = (
        "import resource; from pqsr.core.memory import memory_at_hand, _mapped; "
        "resource.setrlimit(resource.RLIMIT_AS, (_mapped() + (64 << 20),) * 2); "
        "print(memory_at_hand())"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert 0 < int(done.stdout) <= 64 << 20


def test_freed_memory_is_kept_only_where_there_is_room_for_it():
    """glibc keeps freed memory for the next arrays (the ``pqsr`` command's setting), but not
    a quarter of the room under an address-space limit of 64 MiB more than is mapped (16
    MiB, too little to keep arrays of up to 32 MiB); each in a process of its own."""
    from pqsr.core.allocator import keep_freed_memory

    with pytest.raises(ValueError, match="at_most"):
        keep_freed_memory(-1)
    assert keep_freed_memory(16 << 20) is False  # under the arrays it would keep: nothing set
    code = (
        "import os, resource; from pqsr.core.allocator import keep_freed_memory; "
        "from pqsr.core.memory import _mapped; "
        "limit = os.environ.get('LIMIT'); "
        "limit and resource.setrlimit(resource.RLIMIT_AS, (_mapped() + (64 << 20),) * 2); "
        "print(keep_freed_memory())"
    )
    glibc = os.confstr("CS_GNU_LIBC_VERSION") is not None
    for limit, expected in (("", glibc), ("1", False)):
        done = subprocess.run(
            [sys.executable, "-c", code],
            capture_output=True,
            text=True,
            env={**os.environ, "LIMIT": limit},
        )
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip() == str(expected)


def test_generate_refuses_more_scenes_than_the_disk_holds(tmp_path):
    done = pqsr("generate", "--scenes", 10**9, "--out", tmp_path / "g")
    assert done.returncode == 2
    assert done.stderr.startswith("error: --scenes: 1000000000 scenes need about 3600.0 TB")
    assert not (tmp_path / "g").exists()


def test_demo_refuses_more_desks_than_memory_holds(tmp_path):
    done = pqsr("demo", "--annotated", 10**9, "--out", tmp_path / "d")
    assert done.returncode == 2
    assert done.stderr.startswith(
        "error: --annotated: 1000000000 annotated desks and 26 scenes need"
    )
    assert not (tmp_path / "d").exists()


@pytest.mark.parametrize(
    "command",
    [
        ["train", "nope.json", "--out", "m.json"],
        ["evaluate", "nope.json"],
        ["detect", "nope.pcd", "--model", "nope.json", "--json", "x.json"],
        ["calibrate", "nope.json", "--model", "m.json", "--probs", "p.json", "--out", "c.json"],
        ["where", "nope.xml", "--model", "m.json", "--class", "Mug", "--json", "w.json"],
    ],
)
def test_a_missing_input_is_refused_before_any_numerical_library_loads(tmp_path, command):
    """A mistyped path is refused at once (it took seconds, importing scikit-learn first):
    checked by what the process imported, not by a clock."""
    code = (
        "import sys\nfrom pqsr.cli import main\nsys.argv = ['pqsr', *sys.argv[1:]]\n"
        "try:\n    main()\nexcept SystemExit as done:\n"
        "    print(done.code, sorted({'numpy', 'scipy', 'sklearn'} & set(sys.modules)))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code, *command], capture_output=True, text=True, cwd=tmp_path
    )
    assert done.stdout.strip() == "2 []", (done.stdout, done.stderr)
    assert done.stderr.startswith("error: nope."), done.stderr
    assert "no such file or folder" in done.stderr


def test_a_missing_file_of_a_public_data_set_says_how_to_get_it(tmp_path):
    done = pqsr("train", tmp_path / "data" / "kth3d_total" / "scenes.json", "--out", "m.json")
    assert done.returncode == 2
    assert done.stderr.rstrip().endswith(
        "no such file or folder (a file of the public kth3d_total data set: `pqsr data` says "
        "how to get it)"
    )
