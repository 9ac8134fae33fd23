"""Many clouds in one run: files, folders, globs and ROS bags to one JSON line per frame.

``detect_many`` is the flow of ``pqsr detect INPUT... --out RESULTS.jsonl``::

    inputs -> frames (read here, in order) -> detect on workers (pqsr.core.parallel) -> lines

Each line is written and flushed as its frame finishes, in input order, so that an
interrupted run keeps what it did and ``resume=True`` continues after the frames already
written. A frame that cannot be labelled (no table, a damaged message) is a line with an
``error`` and counted; the run goes on.

A line: ``{"source", "frame" (index on the bag's topic, or null for a file), "stamp"
(nanoseconds, or null), "frame_id", "topic", "table": {"plane", "T_table_cloud", "size"},
"objects": [{"id", "box": {"centre", "extents", "yaw"}, "n_points", "distribution",
"label"}], "classes", "run"}`` or ``{"source", "frame", "stamp", "topic" (bags), "error",
"run"}``; ``run`` is :func:`run_digest`, which ``resume`` checks.
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import functools
import glob
import hashlib
import json
import os
import time
import warnings
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, TextIO

import numpy as np

from ..core.parallel import map_ordered
from ..errors import DataFileError, PqsrError, PqsrWarning
from ..io.atomic import open_for_appending
from ..io.bags import BagFrame, FrameError, is_bag, read_bag
from ..io.clouds import PointCloud, read_cloud
from ..segmentation.plane import SegmentationParams

if TYPE_CHECKING:
    from .recogniser import Recogniser

CLOUD_SUFFIXES = (".pcd", ".ply")


FrameKey = tuple[str, str | None, int | None]
"""A frame's identity (:func:`frame_key`): source's real path, topic, index on the topic."""


@dataclass(frozen=True, eq=False)
class Frame:
    """One cloud to label: a file (read by the worker) or a bag message (decoded here)."""

    source: str
    frame: int | None = None
    stamp: int | None = None
    frame_id: str | None = None
    topic: str | None = None
    cloud: PointCloud | None = None
    error: str | None = None
    segments_out: bool = False
    """Give the line every file point's segment (``point_segments``, run-length coded), for a
    recording that carries the cloud (``--with-cloud``)."""

    @property
    def key(self) -> FrameKey:
        """What identifies the frame however its source was spelt: the source's real path,
        the topic and the index on it (see :func:`frame_key`)."""
        return frame_key(self.source, self.topic, self.frame)


def frame_key(source: str, topic: str | None, frame: int | None) -> FrameKey:
    """A frame's identity for ``--resume``: ``./a.pcd``, ``a.pcd`` and its absolute path, or
    a link to it, are one source."""
    return (os.path.realpath(source), topic, frame)


def expand_inputs(inputs: Sequence[str | Path]) -> list[Path]:
    """Clouds and bags named by paths, folders (their clouds and bags, sorted) and globs.

    What a folder or a glob holds is read only if it is a regular file (or a ROS 2 bag
    folder): a FIFO, a device or a socket there, or a link to one, is skipped with a
    :class:`~pqsr.errors.PqsrWarning` naming it, for it could block or never end. Named on
    the command line, it is read, as ``cat`` reads it.

    Raises
    ------
    DataFileError
        For a path that does not exist, a glob that matches nothing, or a file that is
        neither a cloud nor a bag.
    """
    found: list[Path] = []
    for given in inputs:
        text = str(given)
        if not Path(text).exists() and any(c in text for c in "*?["):
            matches = sorted(glob.glob(text, recursive=True))
            if not matches:
                raise DataFileError(text, "matches no file")
            paths = _ordinary([Path(m) for m in matches])
        else:
            paths = [Path(text)]
        for path in paths:
            if is_bag(path):
                found.append(path)
            elif path.is_dir():
                found += _ordinary(
                    sorted(
                        p for p in path.iterdir() if p.suffix.lower() in CLOUD_SUFFIXES or is_bag(p)
                    )
                )
            elif path.suffix.lower() in CLOUD_SUFFIXES:
                if not path.exists():
                    raise DataFileError(path, "no such file")
                found.append(path)
            elif not path.exists():
                raise DataFileError(path, "no such file or folder")
            else:
                raise DataFileError(path, "neither a cloud (.pcd, .ply) nor a ROS bag")
    return found


def _ordinary(paths: Sequence[Path]) -> list[Path]:
    """The paths that are regular files, folders, or missing (dangling links are named when
    read); the others (FIFOs, devices, sockets) skipped with a warning naming each."""
    kept = []
    for path in paths:
        if path.exists() and not (path.is_file() or path.is_dir()):
            warnings.warn(
                f"{path}: skipped, not a regular file (a FIFO, a device or a socket; name "
                "it alone to read it)",
                PqsrWarning,
                stacklevel=3,
            )
            continue
        kept.append(path)
    return kept


def frames(
    paths: Sequence[Path],
    topic: str | None = None,
    every: int = 1,
    start: float | None = None,
    end: float | None = None,
) -> Iterator[Frame]:
    """Every frame of the inputs, in order: a cloud file is one frame (``frame`` None); a
    bag's messages are read lazily (:func:`pqsr.io.bags.read_bag`). A bag that cannot be
    opened is one frame with an ``error``."""
    for path in paths:
        if not is_bag(path):
            yield Frame(str(path))
            continue
        try:
            for item in read_bag(path, topic, every, start, end):
                if isinstance(item, BagFrame):
                    yield Frame(
                        item.source, item.index, item.stamp, item.frame_id, item.topic, item.cloud
                    )
                else:
                    index = item.index if isinstance(item, FrameError) else None
                    yield Frame(str(path), index, error=str(item))
        except DataFileError as error:
            yield Frame(str(path), error=str(error))


def load_recogniser(
    model_file: bytes, source: str, params: SegmentationParams, seed: int, unknown: bool
) -> Recogniser:
    """A :class:`~pqsr.pipeline.recogniser.Recogniser` from a model file's bytes (each worker's
    setup: the bytes travel, not a path, so a cluster needs no shared file system for them)."""
    from ..errors import KnowledgeFileError
    from ..io.files import parse_json
    from ..models.registry import model_from_data
    from .recogniser import Recogniser

    model = model_from_data(parse_json(model_file, source, KnowledgeFileError), source)
    recogniser = Recogniser(model, params, seed)
    recogniser.unknown = unknown
    return recogniser


def detect_frame(recogniser: Recogniser, frame: Frame) -> dict[str, Any]:
    """One frame's JSON line (see the module docstring); never raises for bad input."""
    head = {"source": frame.source, "frame": frame.frame, "stamp": frame.stamp}
    if frame.topic is not None:
        head["topic"] = frame.topic
    if frame.error is not None:
        return {**head, "error": frame.error}
    try:
        cloud = frame.cloud if frame.cloud is not None else read_cloud(frame.source)
        detection = recogniser.detect_cloud(cloud, _scene_id(frame))
    except PqsrError as error:
        return {**head, "error": str(error)}
    except ValueError as error:
        return {**head, "error": f"{frame.source}: {error}"}
    segmented = detection.segmented
    segmentation = segmented.segmentation
    extra: dict[str, Any] = {}
    if frame.segments_out:
        extra["point_segments"] = point_segment_runs(segmented.indices, segmented.cloud.n_input)
    objects = []
    labels = detection.labels
    for i, obj in enumerate(segmented.scene.objects[1:], start=1):
        objects.append(
            {
                "id": obj.id,
                "box": {
                    "centre": obj.centre.tolist(),
                    "extents": obj.extents.tolist(),
                    "yaw": float(obj.yaw),
                },
                "n_points": len(segmented.indices[i - 1]),
                "distribution": dict(
                    zip(detection.classes, detection.reranked[i].tolist(), strict=True)
                ),
                "label": labels[i - 1],
            }
        )
    return {
        **head,
        "frame_id": frame.frame_id,
        "topic": frame.topic,
        "table": {
            "plane": list(segmentation.plane.model),
            "T_table_cloud": segmentation.T_table_cloud.tolist(),
            "size": segmentation.table_size.tolist(),
        },
        "objects": objects,
        "classes": list(detection.classes),
        **extra,
    }


def point_segment_runs(indices: Sequence[np.ndarray], n_points: int) -> list[list[int]]:
    """Every file point's segment (-1 for none), as ``[[segment, run length], ...]``.

    Examples
    --------
    >>> point_segment_runs([np.array([1, 2]), np.array([4])], 6)
    [[-1, 1], [0, 2], [-1, 1], [1, 1], [-1, 1]]
    """
    owner = np.full(n_points, -1, dtype=np.int64)
    for k, positions in enumerate(indices):
        owner[np.asarray(positions, dtype=np.int64)] = k
    if not n_points:
        return []
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    lengths = np.diff(np.r_[starts, n_points])
    return [[int(owner[s]), int(n)] for s, n in zip(starts, lengths, strict=True)]


def _scene_id(frame: Frame) -> str:
    stem = Path(frame.source).stem
    return stem if frame.frame is None else f"{stem}_{frame.frame}"


@dataclass
class BatchSummary:
    """What :func:`detect_many` did: frames labelled, failed (with their first errors), left
    out because an earlier run wrote them, and the seconds it took."""

    done: int = 0
    failed: int = 0
    skipped: int = 0
    seconds: float = 0.0
    errors: list[str] | None = None


def run_digest(
    model_file: bytes,
    params: SegmentationParams,
    seed: int,
    unknown: bool,
    with_cloud: bool = False,
) -> str:
    """What a results file's lines were made with (the ``"run"`` of each line): the first 16
    hex digits of the SHA-256 of the model file and of the settings that change a line (and
    ``with_cloud``, which adds every point's segment, only when set)."""
    chosen: dict[str, Any] = {
        "segmentation": dataclasses.asdict(params),
        "seed": seed,
        "unknown": unknown,
    }
    if with_cloud:
        chosen["with_cloud"] = True
    settings = json.dumps(chosen, sort_keys=True, default=str)
    return hashlib.sha256(model_file + b"\0" + settings.encode()).hexdigest()[:16]


def written_keys(path: Path, run: str) -> set[FrameKey]:
    """The frames (:meth:`Frame.key`) a results file holds, each line checked to be of this
    ``run`` (:func:`run_digest`); a last line cut short by an interrupted run is not counted.

    Raises
    ------
    DataFileError
        For a file that is not a results file, or whose lines another model or other
        settings made (appending to it would mix two runs in one file).
    """
    return _read_results(path, run)[0]


def _read_results(path: Path, run: str) -> tuple[set[FrameKey], int, bytes | None]:
    """What :func:`written_keys` gives, with the offset just past the file's last newline
    and, when the file does not end in one, its last line if that line is cut short (None
    when that line is whole, or there is none)."""
    keys = set()
    end, cut = 0, None
    with open(path, "rb") as stream:
        for number, line in enumerate(stream, start=1):
            whole = line.endswith(b"\n")
            try:
                entry = json.loads(line)
                key = frame_key(entry["source"], entry.get("topic"), entry["frame"])
            except (ValueError, KeyError, TypeError):
                if not whole:
                    cut = line  # the cut-off last line of an interrupted run
                    break
                raise DataFileError(path, "not a pqsr detect results file (JSON lines)") from None
            written = entry.get("run")
            if written != run:
                made = f"run {written}" if written else "an older pqsr, which recorded no run"
                raise DataFileError(
                    path,
                    f"line {number} was made by another model or other settings ({made}; "
                    f"this is run {run}); give another --out",
                )
            keys.add(key)
            if whole:
                end += len(line)
    return keys, end, cut


def detect_many(
    inputs: Sequence[str | Path],
    model: str | Path,
    out: str | Path,
    params: SegmentationParams | None = None,
    seed: int = 0,
    unknown: bool = True,
    topic: str | None = None,
    every: int = 1,
    start: float | None = None,
    end: float | None = None,
    workers: int = 1,
    scheduler: str | None = None,
    resume: bool = False,
    progress: Callable[[int, int, int], None] | None = None,
    with_cloud: bool = False,
) -> BatchSummary:
    """Label every frame of the inputs with one model, one JSON line a frame into ``out``.

    Parameters
    ----------
    inputs : sequence of str or Path
        Clouds, folders, globs and bags (:func:`expand_inputs`).
    model : str or Path
        A model file from ``pqsr train``.
    out : str or Path
        The JSON lines file; it must not exist, unless ``resume``. A ``.mcap`` or ``.bag``
        name is a recording (:mod:`pqsr.io.recording_output`), made from the JSON lines
        written beside it as ``<out>.jsonl``.
    workers, scheduler
        As :func:`pqsr.core.parallel.map_ordered`: the output is the same however it runs.
    resume : bool
        Continue ``out``: frames it already holds are left out.
    progress : callable (done, failed, skipped), optional
    with_cloud : bool
        Each line also gives every file point's segment (``point_segments``), and a
        recording ``out`` carries each frame's cloud with them
        (:func:`pqsr.io.recording_output.write_recording`).

    Raises
    ------
    DataFileError
        For an input that does not exist, a bad model file, or ``out`` existing without
        ``resume``. Bad frames are not raised: they are lines with an ``error``.
    """
    from ..io.files import read_bytes
    from ..io.recording_output import recording_kind, write_recording

    kind = recording_kind(out)
    if kind is not None:
        # A recording is made from the rows, kept beside it (``results.mcap.jsonl``): resume,
        # workers and schedulers then work on the rows exactly as for JSON Lines.
        out = Path(out)
        if out.exists() and not resume:
            raise DataFileError(out, "exists; give --resume to continue it, or another --out")
        rows = out.with_name(out.name + ".jsonl")
        summary = detect_many(
            inputs, model, rows, params, seed, unknown, topic, every, start, end, workers,
            scheduler, resume, progress, with_cloud,
        )  # fmt: skip
        if summary.done + summary.skipped:
            write_recording(rows, out, kind, with_cloud)
        return summary

    began = time.perf_counter()
    out = Path(out)
    paths = expand_inputs(inputs)
    if not paths:
        raise DataFileError(
            ", ".join(map(str, inputs)), "holds no cloud (.pcd, .ply) and no ROS bag"
        )
    params = SegmentationParams() if params is None else params
    model_file = read_bytes(model)
    # A bad model file fails here, once, naming it; the serial loop uses this recogniser,
    # each worker loads its own from the same bytes.
    loaded = load_recogniser(model_file, str(model), params, seed, unknown)
    run = run_digest(model_file, params, seed, unknown, with_cloud)
    done_before: set[Any] = set()
    if out.is_dir():
        raise DataFileError(out, "is a folder; give a results file (.jsonl)")
    regular = out.is_file() or not out.exists()  # a FIFO or /dev/stdout is written as a stream
    if regular and out.exists() and not resume:
        raise DataFileError(out, "exists; give --resume to continue it, or another --out")
    stream: TextIO | None = None
    with contextlib.ExitStack() as closing:
        if resume and regular and out.exists():
            # Held for the whole run: a second writer is refused, not interleaved.
            stream = closing.enter_context(_locked_for_appending(out))
            done_before, end, cut = _read_results(out, run)
            _end_on_a_whole_line(out, end, cut)
        elif not regular:
            # A stream (a FIFO, a device) is opened now: one with no reader is refused before
            # any work. A new file is made with the first result, so a run that labels no
            # frame makes none.
            stream = closing.enter_context(open_for_appending(out))
        summary = BatchSummary(errors=[])
        skipped = 0

        def todo() -> Iterator[Frame]:
            nonlocal skipped
            for frame in frames(paths, topic, every, start, end):
                if frame.key in done_before:
                    skipped += 1
                    continue
                yield dataclasses.replace(frame, segments_out=True) if with_cloud else frame

        setup: Callable[[], Any] = functools.partial(
            load_recogniser, model_file, str(model), params, seed, unknown
        )
        if workers == 1 and scheduler is None:
            setup = functools.partial(_same, loaded)
        for line in map_ordered(detect_frame, todo(), setup, workers, scheduler, batch=4):
            if stream is None:  # a new file, made now (one made meanwhile is refused)
                stream = closing.enter_context(_new_results_file(out))
            line["run"] = run
            stream.write(json.dumps(line, separators=(",", ":")) + "\n")
            stream.flush()
            if "error" in line:
                summary.failed += 1
                if len(summary.errors) < 20:  # type: ignore[arg-type]
                    summary.errors.append(line["error"])  # type: ignore[union-attr]
            else:
                summary.done += 1
            if progress is not None:
                progress(summary.done, summary.failed, skipped)
        if regular and stream is not None:
            os.fsync(stream.fileno())
        summary.skipped = skipped
    summary.seconds = time.perf_counter() - began
    return summary


def _same(value: Any) -> Any:
    return value


def _locked_for_appending(path: Path) -> TextIO:
    """An existing results file opened to append, under an exclusive advisory lock.

    Raises
    ------
    DataFileError
        When another run holds it.
    """
    stream = open_for_appending(path)
    try:
        fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        stream.close()
        raise DataFileError(path, "another pqsr detect is writing it; wait for it to end") from None
    return stream


def _new_results_file(path: Path) -> TextIO:
    """A results file made now, and locked as :func:`_locked_for_appending` locks one.

    Raises
    ------
    DataFileError
        When the file appeared since the run began (another run made it).
    """
    try:
        stream = open(path, "x", encoding="utf-8")
    except FileExistsError:
        raise DataFileError(
            path, "was made by another run meanwhile; give --resume to continue it"
        ) from None
    except OSError as error:
        raise DataFileError(path, f"cannot write ({error.strerror})") from None
    fcntl.flock(stream.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    return stream


def _end_on_a_whole_line(path: Path, end: int, cut: bytes | None) -> None:
    """End a results file on a whole line before appending to it (see :func:`_read_results`).

    A last line without its newline that is a whole results line (a file edited by hand, or
    cut just before its newline) gets the newline; one cut short (a run killed while writing
    it) is dropped, with a warning saying how many bytes, and only that line.
    """
    with open(path, "rb+") as stream:
        size = stream.seek(0, os.SEEK_END)
        if size == end:
            return
        if cut is None:
            stream.write(b"\n")
            return
        stream.truncate(end)
    warnings.warn(
        f"{path}: dropped its last line, cut short by an interrupted run ({len(cut):,} bytes)",
        PqsrWarning,
        stacklevel=3,
    )
