"""``records.jsonl.gz``: everything a results folder's tables and ``results.md`` read from its runs.

A run folder (``runs/<condition>/<model>/<seed>/``) holds raw logs that are large and that nothing
but the aggregation reads: ``monitor.csv``, ``progress.csv``, the tensorboard events and
``model.zip``. Aggregation (:func:`~sb3_penguin.experiments.reproduce.publish.aggregate`) writes
what it read from them into ``<out>/records.jsonl.gz``, one JSON record per finished run:

- ``run_dir`` (relative to the results folder), ``condition``, ``model``, ``env_id``, ``policy``,
  ``seed``, ``env_kwargs``;
- ``config`` and ``cell``: the contents of the run's ``config.yml`` and ``cell.yml`` (empty for
  runs written before ``cell.yml`` existed);
- ``curve``: the binned learning curve, ``[bin end, mean return]`` pairs;
- ``returns``: ``final``, ``first``, ``mean``, ``auc`` and ``episodes`` (see
  :mod:`~sb3_penguin.experiments.reproduce.aggregation`);
- ``alpha``: ``step, mean, min, max`` per rollout (graph policies only);
- ``health``: :func:`~sb3_penguin.experiments.reproduce.aggregation.training_health`;
- ``diagnostics``: what needed the trained model
  (:func:`~sb3_penguin.experiments.reproduce.diagnostics.run_diagnostics`: equivariance error, alpha
  heatmap rows, decoy alpha);
- ``trained_model``: ``file`` (``model.zip``, or :data:`~sb3_penguin.experiments.reproduce.runner.MODEL_RECORD`
  where the grid removed it), ``sha256`` and ``bytes`` of the trained model;
- ``random_action_return``: the random-action return of the run's env (the report's reference line).

With the records, the run folders need not be in the results folder
(:func:`~sb3_penguin.experiments.reproduce.publish.compact` moves them to ``logs/raw/``):
aggregation reads a recorded run whose folder is absent from its record, the grid counts it as
finished (it is never retrained) and checks its cell and hyperparameters from the record, and
:func:`~sb3_penguin.experiments.reproduce.publish.rebuild_report` rebuilds the tables and
``results.md`` from the committed files alone. The file is gzip'd JSON lines without a timestamp
in the gzip header (the same records give the same bytes); NaN and infinities are written as JSON's
``NaN`` and ``Infinity`` (Python's :mod:`json` reads them back).
"""

from __future__ import annotations

import gzip
import hashlib
import io
import json
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sb3_penguin.experiments.reproduce.aggregation import RunRecord

#: The records of a results folder, beside its tables.
RECORDS_FILE = "records.jsonl.gz"
#: Version of a record's layout: a file of another version is refused, not misread.
RECORD_VERSION = 1
#: The raw files of a run folder that the records replace (what leaves the tree).
RAW_FILES = ("monitor.csv", "progress.csv", "model.zip", "events.out.tfevents.*")

#: A run's key: ``(condition, model, seed)``.
Key = tuple[str, str, int]


class RecordError(ValueError):
    """A records file that this version cannot read."""


def key_of(row: Mapping[str, Any]) -> Key:
    """``(condition, model, seed)`` of a record."""
    return (str(row["condition"]), str(row["model"]), int(row["seed"]))


def sha256_of(path: Path) -> str:
    """SHA-256 of a file, hex."""
    digest = hashlib.sha256()
    with Path(path).open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _plain(value: Any) -> Any:
    # YAML may give dates and tuples; NumPy scalars come from the computations.
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item") and not isinstance(value, (str, bytes)):
        return value.item()
    if isinstance(value, (str, int, float, bool)) or value is None:
        return value
    return str(value)


def encode(rows: Iterable[Mapping[str, Any]]) -> bytes:
    """The bytes of a records file: one JSON line per row, gzip'd with mtime 0."""
    text = "".join(json.dumps(_plain(row), allow_nan=True, separators=(",", ":")) + "\n" for row in rows)
    buffer = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buffer, mtime=0, compresslevel=9) as handle:
        handle.write(text.encode())
    return buffer.getvalue()


def write_records(out: Path, rows: Iterable[Mapping[str, Any]]) -> Path:
    """Write ``<out>/records.jsonl.gz`` (replacing it).

    :return: its path.
    """
    path = Path(out) / RECORDS_FILE
    data = encode(rows)
    if not path.is_file() or path.read_bytes() != data:
        path.write_bytes(data)
    return path


def read_records(out: Path) -> list[dict[str, Any]]:
    """The records of ``<out>/records.jsonl.gz``, in file order (empty without the file).

    :raises RecordError: for a record of another :data:`RECORD_VERSION`.
    """
    path = Path(out) / RECORDS_FILE
    if not path.is_file():
        return []
    with gzip.open(path, "rt") as handle:
        rows = [json.loads(line) for line in handle if line.strip()]
    for row in rows:
        if row.get("record_version") != RECORD_VERSION:
            raise RecordError(
                f"{path}: a record of version {row.get('record_version')}, this code reads {RECORD_VERSION}"
            )
    return rows


def recorded(out: Path) -> dict[Key, dict[str, Any]]:
    """The records of ``out`` by ``(condition, model, seed)``."""
    return {key_of(row): row for row in read_records(out)}


def to_record(
    record: RunRecord,
    out: Path,
    model: Mapping[str, Any],
    random_action_return: float | None = None,
) -> dict[str, Any]:
    """The record of one run (what :meth:`~sb3_penguin.experiments.reproduce.aggregation.RunRecord.from_record` reads back).

    :param record: the run, as aggregation read it.
    :param out: its results folder.
    :param model: ``file``, ``sha256`` and ``bytes`` of its trained model.
    :param random_action_return: its env's random-action return, if known.
    """
    return {
        "record_version": RECORD_VERSION,
        "run_dir": Path(record.path).relative_to(out).as_posix(),
        "condition": record.condition,
        "model": record.model,
        "env_id": record.env_id,
        "policy": record.policy,
        "seed": record.seed,
        "env_kwargs": record.env_kwargs,
        "config": record.config,
        "cell": record.cell,
        "curve": [[int(step), float(value)] for step, value in record.curve],
        "returns": {
            "final": record.final_return,
            "first": record.first_return,
            "mean": record.mean_return,
            "auc": record.auc,
            "episodes": record.n_episodes,
        },
        "alpha": record.alpha,
        "health": record.health,
        "diagnostics": record.diagnostics,
        "trained_model": dict(model),
        "random_action_return": random_action_return,
    }
