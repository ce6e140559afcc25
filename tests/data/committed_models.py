"""The trained models that the tests load, copied from results folders whose run folders
(``model.zip`` included) are not in the tree.

Each is one run's ``model.zip``, byte for byte, as the repository held it at :data:`SOURCE_COMMIT`;
its SHA-256 is the one its results folder's ``records.jsonl.gz`` states
(``tests/test_records.py`` checks that). From the repository root::

    python tests/data/committed_models.py          # write tests/data/models/ from git history
    python tests/data/committed_models.py --check  # only compare them with the records
"""

from __future__ import annotations

import argparse
import gzip
import hashlib
import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
#: Where the copies are.
MODELS_DIR = ROOT / "tests" / "data" / "models"
#: A commit whose tree holds every source model.
SOURCE_COMMIT = "7b78fe13e50a8215fc2ab0594447cbe6d3325ba0"
#: ``(results folder, condition, model, seed)`` of every model the tests load.
MODELS = (
    ("quick", "TagSafety-v0", "penguin", 0),
    ("quick", "TagSafety-v0", "gnn", 0),
    ("quick", "TagSafety-v0", "penguin_hand", 0),
    ("quick", "SpreadBias-v0", "egnn", 0),
    ("quick", "SpreadBias-v0", "e2gn2", 0),
    ("quick", "SpreadDecoy-v0", "egnn", 0),
    ("quick", "Tag-v0", "gnn", 0),
    ("edge-mlp-check", "TagSafety-v0", "penguin", 0),
)


def model_path(folder: str, condition: str, model: str, seed: int) -> Path:
    """Where the copy of ``results/<folder>/runs/<condition>/<model>/<seed>/model.zip`` is."""
    return MODELS_DIR / folder / condition / model / f"{seed}.zip"


def source(folder: str, condition: str, model: str, seed: int) -> str:
    """The model's path in the tree of :data:`SOURCE_COMMIT`."""
    return f"results/{folder}/runs/{condition}/{model}/{seed}/model.zip"


def recorded_sha256(folder: str, condition: str, model: str, seed: int) -> str | None:
    """The model's SHA-256 as ``results/<folder>/records.jsonl.gz`` states it (None without a record)."""
    path = ROOT / "results" / folder / "records.jsonl.gz"
    if not path.is_file():
        return None
    with gzip.open(path, "rt") as handle:
        for line in handle:
            row = json.loads(line)
            if (row["condition"], row["model"], int(row["seed"])) == (condition, model, seed):
                return (row.get("trained_model") or {}).get("sha256")
    return None


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--check", action="store_true", help="compare the copies with the records only")
    args = parser.parse_args(argv)
    problems = 0
    for entry in MODELS:
        path = model_path(*entry)
        if not args.check:
            data = subprocess.run(
                ["git", "show", f"{SOURCE_COMMIT}:{source(*entry)}"],
                cwd=ROOT,
                check=True,
                capture_output=True,
            ).stdout
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(data)
        digest = hashlib.sha256(path.read_bytes()).hexdigest()
        recorded = recorded_sha256(*entry)
        state = (
            "no record" if recorded is None else ("= record" if recorded == digest else "DIFFERS from record")
        )
        problems += recorded is not None and recorded != digest
        print(f"{path.relative_to(ROOT)}: {path.stat().st_size} bytes, sha256 {digest[:12]} {state}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
