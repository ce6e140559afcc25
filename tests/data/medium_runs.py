"""The raw training logs of the medium-grid runs that ``tests/test_training_health.py`` reads.

Each is one run's ``progress.csv`` (its :data:`~sb3_penguin.experiments.reproduce.aggregation.PROGRESS_COLUMNS`
only) and ``monitor.csv`` (byte for byte), gzip'd without a timestamp, under
``tests/data/runs/medium/<condition>/<model>/<seed>/``; the training health read from them is the
one ``results/medium/records.jsonl.gz`` (or the run folder) gives. From the repository root::

    python tests/data/medium_runs.py                                 # from results/medium/runs/
    python tests/data/medium_runs.py --source logs/raw/medium/runs   # from a compacted folder's raw runs
"""

from __future__ import annotations

import argparse
import csv
import gzip
import io
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: Where the copies are.
RUNS_DIR = ROOT / "tests" / "data" / "runs" / "medium"
#: ``<condition>/<model>/<seed>`` of every run the tests read.
RUNS = (
    "Tag-v0/gnn/1",
    "TagBias-v0/gnn/1",
    "Tag-v0/e2gn2/4",
    "Tag-v0/penguin/4",
    "TagDecoy-v0/blend/0",
    "TagSafety-v0/penguin/1",
    "Spread-v0/e2gn2/3",
)
#: The ``progress.csv`` columns that the training health reads.
PROGRESS = ("time/total_timesteps", "time/time_elapsed", "train/value_loss", "train/approx_kl")


def _gzip(data: bytes) -> bytes:
    buffer = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buffer, mtime=0, compresslevel=9) as handle:
        handle.write(data)
    return buffer.getvalue()


def progress_columns(text: str) -> str:
    """``progress.csv`` cut to :data:`PROGRESS`."""
    output = io.StringIO()
    writer = csv.DictWriter(output, PROGRESS, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    writer.writerows(csv.DictReader(io.StringIO(text)))
    return output.getvalue()


def unpack(run: str, target: Path) -> Path:
    """Write the run's ``progress.csv`` and ``monitor.csv`` into ``target/<run>/``; return that folder."""
    folder = Path(target) / run
    folder.mkdir(parents=True, exist_ok=True)
    for name in ("progress.csv", "monitor.csv"):
        (folder / name).write_bytes(gzip.decompress((RUNS_DIR / run / f"{name}.gz").read_bytes()))
    return folder


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--source", type=Path, default=ROOT / "results" / "medium" / "runs")
    args = parser.parse_args(argv)
    for run in RUNS:
        folder = RUNS_DIR / run
        folder.mkdir(parents=True, exist_ok=True)
        progress = progress_columns((args.source / run / "progress.csv").read_text())
        (folder / "progress.csv.gz").write_bytes(_gzip(progress.encode()))
        (folder / "monitor.csv.gz").write_bytes(_gzip((args.source / run / "monitor.csv").read_bytes()))
        size = sum(path.stat().st_size for path in folder.iterdir())
        print(f"{folder.relative_to(ROOT)}: {size} bytes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
