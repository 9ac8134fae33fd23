"""The demo's fitted models kept beside its scenes, so that a second run on the same folder
does not fit them again.

A run on reused scenes spends most of its time fitting: the learned model's context on 200
annotated desks takes longer than segmenting, re-ranking and drawing together. The models
depend only on what :func:`cache_key` records (the scenes' checksums, the counts, the seed,
the class set and the code that fits them), so a model file saved under the same key is the
model a new fit would make; anything else (another seed, a changed scene, an edited source
file of pqsr) fits anew. The cache is ``models/manifest.json``, the key and each model file's
SHA-256, and one model file a model, each written atomically; a file changed since, or a
manifest that does not parse, is never read as a model: the model is fitted again.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import DataFileError
from ..io.atomic import write_text_atomic
from ..io.files import file_sha256, read_manifest, source_digest
from ..models.base import SceneModel
from ..models.files import load_model, save_model

MANIFEST = "manifest.json"


def cache_key(**settings: Any) -> dict[str, Any]:
    """What the models depend on: ``settings`` (JSON values) and the code that fits them
    (:func:`pqsr.io.files.source_digest`): a model fitted by other code is not the model this
    code fits."""
    return {"format": "pqsr-demo-models", **settings, "code": source_digest()}


def cached_models(
    folder: Path,
    names: Sequence[str],
    key: Mapping[str, Any],
    fit: Callable[[Sequence[str]], Mapping[str, SceneModel]],
) -> dict[str, SceneModel]:
    """Models ``names`` from ``folder`` where saved under ``key``; ``fit`` (given the names
    missing) makes the rest, which are saved there for the next run.

    Returns
    -------
    dict of model name to fitted SceneModel, in the order of ``names``
    """
    recorded = read_manifest(folder / MANIFEST) or {}
    kept = recorded.get("models", {}) if recorded.get("key") == dict(key) else {}
    models: dict[str, SceneModel] = {}
    for name in names:
        path = folder / f"{name}.json"
        if isinstance(kept, dict) and kept.get(name) == file_sha256(path):
            try:
                models[name] = load_model(path)
            except (DataFileError, ValueError):
                pass  # damaged since: fitted again below
    missing = [n for n in names if n not in models]
    if missing:
        folder.mkdir(parents=True, exist_ok=True)
        (folder / MANIFEST).unlink(missing_ok=True)  # no stale key while files change
        for name, model in fit(missing).items():
            save_model(model, folder / f"{name}.json")
            models[name] = model
        digests = {n: file_sha256(folder / f"{n}.json") for n in names}
        write_text_atomic(
            folder / MANIFEST, json.dumps({"key": dict(key), "models": digests}, indent=1)
        )
    return {name: models[name] for name in names}
