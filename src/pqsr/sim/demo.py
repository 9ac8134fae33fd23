"""The paper's experiment end to end on simulated Kinect V2 desks (``pqsr demo``).

26 scenes of 13 desk owners (two each) are generated (or reused), every cloud goes through the
whole point-cloud pipeline (support plane, segmentation, boxes, features), and segments are
matched to the annotations by point indices. As real data comes (many desks annotated with
boxes, few recorded as clouds), context is learned from
:data:`pqsr.defaults.DEMO_ANNOTATED` annotated desks of other owners
(:func:`pqsr.sim.desks.annotated_desks`, boxes only) and perception from 6
clouds (the first three owners); both are evaluated on the clouds of the other 20 scenes (ten
owners neither saw). Objects the segmentation missed are listed with the reason, not scored.
"""

from __future__ import annotations

import fcntl
import json
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..core.classes import DEMO_MANY_CLASSES, PAPER_CLASSES
from ..core.memory import disk_at_hand, memory_at_hand, refuse_beyond
from ..defaults import DEFAULT_GROUP, DEMO_ANNOTATED, DEMO_CLASS_SETS
from ..errors import DataFileError, ParameterError
from ..evaluation.runs import explicit_fold, fit_on_all_training, run_evaluation
from ..io.annotations import load_scenes
from ..io.atomic import all_or_none, write_json, write_text_atomic
from ..io.files import file_sha256, read_manifest
from ..models.registry import make_model
from ..perception.front_ends import BoxObserver, CloudObserver
from ..report.evaluation_report import evaluation_document, write_html_report, write_png_report
from ..report.figures import report_figures
from .desks import SCENE_FILE_BYTES, SIMULATOR_VERSION, annotated_desks, generate_dataset
from .model_cache import cache_key, cached_models

N_SCENES, N_TRAIN, PER_OWNER = 26, 6, 2

ANNOTATED_DESK_BYTES = 50e3
SCANNED_SCENE_BYTES = 4e6
"""What the demo holds in memory for each annotated desk (its boxes, features and the context
fit's pairs) and for each scanned scene (its segments and their points), bytes: about twice
what the peak resident memory of ``pqsr demo`` grows by a desk between 200 and 1000 annotated
desks (``/usr/bin/time -v``), and a frame's arrays. The demo's counts are checked against the
memory at hand with them before anything is made."""
CLASS_SETS = dict(zip(DEMO_CLASS_SETS, (PAPER_CLASSES, DEMO_MANY_CLASSES), strict=True))
"""The classes of each of :data:`pqsr.defaults.DEMO_CLASS_SETS`."""
MANIFEST = "manifest.json"
LOCK = ".pqsr-demo.lock"


def ensure_scenes(
    folder: Path,
    n_scenes: int = N_SCENES,
    seed: int = 0,
    progress: Callable[..., Any] | None = None,
) -> list[Path]:
    """The annotation files of the demo's scenes, generated unless the folder already holds
    exactly the same set.

    ``manifest.json`` records the count, the seed and the SHA-256 of every file of the set; it
    is removed before a generation starts and written when it ends, so a generation that was
    interrupted, a file changed since, or a set made with another seed is never reused: it is
    generated again. Hold :func:`folder_lock` while calling this.
    """
    manifest = folder / MANIFEST
    expected = {
        "format": "pqsr-demo-scenes",
        "n_scenes": n_scenes,
        "seed": seed,
        "scenes_per_owner": PER_OWNER,
        "simulator": SIMULATOR_VERSION,
    }
    recorded = read_manifest(manifest)
    if recorded is not None and {k: recorded.get(k) for k in expected} == expected:
        digests = recorded.get("sha256")
        if (
            isinstance(digests, dict)
            and digests
            and all(
                isinstance(name, str) and "/" not in name and file_sha256(folder / name) == digest
                for name, digest in digests.items()
            )
        ):
            files = [folder / name for name in recorded.get("files", [])]
            if len(files) == n_scenes and all(f.name in digests for f in files):
                return files
    manifest.unlink(missing_ok=True)
    files = generate_dataset(n_scenes, seed, folder, PER_OWNER, progress)
    written = [
        p for f in files for p in (f, f.with_suffix(".pcd"), f.with_suffix(".viewpoint.json"))
    ]
    write_text_atomic(
        manifest,
        json.dumps(
            {
                **expected,
                "files": [f.name for f in files],
                "sha256": {p.name: file_sha256(p) for p in written},
            },
            indent=1,
        ),
    )
    return files


@contextmanager
def folder_lock(folder: Path) -> Iterator[None]:
    """Hold the demo folder for one run: a second run on the same folder is refused while the
    first writes it (an advisory lock on ``folder/.pqsr-demo.lock``, released when the
    process ends, however it ends).

    Raises
    ------
    DataFileError
        When another run holds the folder, or the folder cannot be made.
    """
    try:
        folder.mkdir(parents=True, exist_ok=True)
        handle = open(folder / LOCK, "a")  # held for the whole block
    except OSError as error:
        raise DataFileError(folder, f"cannot write the demo folder ({error.strerror})") from None
    try:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise DataFileError(
                folder,
                "another pqsr demo is writing this folder; wait for it to end or give "
                "another --out",
            ) from None
        yield
    finally:
        handle.close()


@dataclass(frozen=True)
class DemoResult:
    """What :func:`run_demo` measured and wrote.

    Attributes
    ----------
    results : dict of model name to (report, pooled predictions)
    split : dict
    document : dict
        ``results.json``'s content.
    missed : int
        Annotated objects of the class set no segment matched (counted, not scored).
    written : list of Path
        ``results.json`` and ``report.html``.
    """

    results: dict[str, Any]
    split: dict[str, Any]
    document: dict[str, Any]
    missed: int
    written: list[Path]


def run_demo(
    folder: Path,
    models: Sequence[str] = ("paper", "learned"),
    n_scenes: int = N_SCENES,
    n_train: int = N_TRAIN,
    seed: int = 0,
    progress: Callable[[str, int, int], None] | None = None,
    n_annotated: int = DEMO_ANNOTATED,
    class_set: str = "paper",
) -> DemoResult:
    """Generate (or reuse), segment, learn perception from ``n_train`` scenes and context from
    ``n_annotated`` annotated desks, evaluate on the rest of the scenes, and write
    ``results.json`` and ``report.html`` (pictures in ``report_files/``) into ``folder``;
    ``class_set`` is a key of :data:`CLASS_SETS`.
    """
    if not 1 <= n_train < n_scenes:
        raise ParameterError(
            "n_train", f"must be at least 1 and fewer than the {n_scenes} scenes; got {n_train}"
        )
    if not models:
        raise ValueError("no models to run")
    if class_set not in CLASS_SETS:
        raise ValueError(f"class set must be one of {', '.join(CLASS_SETS)}; got {class_set!r}")
    if n_annotated < 1:
        raise ValueError(f"need at least one annotated desk for context; got {n_annotated}")
    for name in models:
        make_model(name)  # unknown names fail before any work
    needed = n_annotated * ANNOTATED_DESK_BYTES + n_scenes * SCANNED_SCENE_BYTES
    what = f"{n_annotated} annotated desks and {n_scenes} scenes"
    refuse_beyond("n_annotated", what, needed, memory_at_hand(), "memory")
    if not (folder / "scenes").exists():
        what = f"{n_scenes} scenes"
        refuse_beyond("n_scenes", what, n_scenes * SCENE_FILE_BYTES, disk_at_hand(folder), "disk")
    scene_folder = folder / "scenes"

    def generated(number: int) -> None:
        if progress is not None:
            progress("generating scenes", number + 1, n_scenes)

    def segmented(count: int) -> None:
        if progress is not None:
            progress("segmenting clouds", count, n_scenes)

    with folder_lock(folder):
        return _run(
            folder,
            scene_folder,
            models,
            (n_scenes, n_train, n_annotated),
            CLASS_SETS[class_set],
            seed,
            generated,
            segmented,
        )


def _run(
    folder: Path,
    scene_folder: Path,
    models: Sequence[str],
    counts: tuple[int, int, int],
    classes: Sequence[str],
    seed: int,
    generated: Callable[..., Any] | None,
    segmented: Callable[..., Any] | None,
) -> DemoResult:
    n_scenes, n_train, n_annotated = counts
    files = ensure_scenes(scene_folder, n_scenes, seed, generated)
    scenes = load_scenes(files)
    clouds = {s.id: Path(f).with_suffix(".pcd") for s, f in zip(scenes, files, strict=True)}
    observer = CloudObserver(clouds, classes, others="reference", progress=segmented)
    desks = annotated_desks(n_annotated, seed, PER_OWNER)
    boxes = BoxObserver(classes, others="reference", seed=seed)
    context_from = [boxes(desk) for desk in desks]
    folds = [explicit_fold(scenes[:n_train], scenes[n_train:])]
    # One fold: the models the report draws are the fold's own, fitted once (or, on the same
    # scenes and settings, read back from the run before).
    key = cache_key(
        scenes=file_sha256(scene_folder / MANIFEST),
        n_train=n_train,
        n_annotated=n_annotated,
        seed=seed,
        classes=list(classes),
    )
    fitted = cached_models(
        folder / "models",
        models,
        key,
        lambda missing: fit_on_all_training(folds, observer, missing, context_from=context_from),
    )
    results = run_evaluation(folds, observer, models, context_from=context_from, fitted=fitted)
    split = {
        "kind": "demo",
        "group_pattern": DEFAULT_GROUP,
        "seed": seed,
        "n_train": n_train,
        "n_test": n_scenes - n_train,
        "n_annotated": len(desks),
        "n_annotated_owners": len({o.group for o in context_from}),
        "sources": [str(scene_folder)],
    }
    document = evaluation_document(results, split)
    figures = report_figures(results, fitted, folds, observer)
    missed = sum(len(v) for v in observer.missed.values())
    with all_or_none():
        write_json(folder / "results.json", document)
        pictures = write_png_report(folder / "report_files", figures)
        report = write_html_report(
            folder / "report.html", results, split, figures, pictures, observer.missed
        )
    return DemoResult(results, split, document, missed, [folder / "results.json", report])
