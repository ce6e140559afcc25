"""The paper's MPE suite on mpe2: scenarios with composable asymmetries, the scripted evader, the
array-level simulator and its PettingZoo view."""

from penguin_envs.mpe.asymmetries import ObservationBias, PenaltyRegion, RandomWalkDecoys
from penguin_envs.mpe.core import ACTION_BOUND, MAX_FORCE, MPECore, clip_by_norm
from penguin_envs.mpe.evader import EvaderPolicy, evader_force
from penguin_envs.mpe.parallel import MPEGraphParallelEnv, parallel_env
from penguin_envs.mpe.scenarios import NODE_TYPES, SpreadScenario, TagScenario

__all__ = [
    "ACTION_BOUND",
    "MAX_FORCE",
    "NODE_TYPES",
    "EvaderPolicy",
    "MPECore",
    "MPEGraphParallelEnv",
    "ObservationBias",
    "PenaltyRegion",
    "RandomWalkDecoys",
    "SpreadScenario",
    "TagScenario",
    "clip_by_norm",
    "evader_force",
    "parallel_env",
]
