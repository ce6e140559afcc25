"""Write rendered frames of MPE variants as PNG files (the pictures in the docs).

Example::

    python -m penguin_envs.mpe.frames --out docs/img --ids TagSafety-v0 SpreadDecoy-v0 TagDecoy-v0
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from PIL import Image

from penguin_envs.families import MPE_IDS
from penguin_envs.mpe.core import MPECore


def write_frames(ids: Sequence[str], out: Path, seed: int = 0, steps: int = 0) -> list[Path]:
    """Write one ``rgb_array`` frame of each MPE ID as ``out/<ID>.png``.

    :param steps: random actions (seeded) taken after ``reset(seed)`` before the frame is drawn.
    :return: the paths written.
    """
    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for env_id in ids:
        core = MPECore(env_id, render_mode="rgb_array")
        core.reset(seed=seed)
        rng = np.random.default_rng(seed)
        for _ in range(steps):
            core.step(rng.uniform(-1.0, 1.0, (core.n_agents, 2)))
        frame = core.render()
        core.close()
        assert frame is not None
        path = out / f"{env_id}.png"
        Image.fromarray(frame).save(path, optimize=True)
        paths.append(path)
    return paths


def main(argv: list[str] | None = None) -> None:
    """Command-line entry point: write PNG frames of MPE variants."""
    parser = argparse.ArgumentParser(description="Write one rendered frame per MPE variant as PNG.")
    parser.add_argument("--out", type=Path, default=Path("docs/img"))
    parser.add_argument("--ids", nargs="+", default=list(MPE_IDS), choices=MPE_IDS, metavar="ID")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--steps", type=int, default=0, help="random steps before the frame")
    args = parser.parse_args(argv)
    for path in write_frames(args.ids, args.out, args.seed, args.steps):
        print(f"wrote {path}")


if __name__ == "__main__":
    main()
