"""rl-zoo reaches the same parameter sharing: ``--gym-packages penguin_envs`` plus the YAML's
``vec_env_wrapper`` applied to the DummyVecEnv of Monitor-wrapped team envs that rl-zoo builds."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile

import pytest
from conftest import ROOT

YAML = """
SpreadBias-v0:
  n_timesteps: 150
  policy: {policy}
  n_envs: 2
  n_steps: 25
  batch_size: 75
  n_epochs: 1
  env_kwargs:
    max_cycles: 10
  policy_kwargs: "dict(net_arch=[8])"
  vec_env_wrapper:
    - penguin_envs.vec_env.AgentSlotsVecEnv:
        flatten: {flatten}
"""


@pytest.mark.expensive
@pytest.mark.parametrize(("policy", "flatten"), [("MlpPolicy", "true"), ("MultiInputPolicy", "false")])
def test_rl_zoo_trains_with_agent_slots(tmp_path, policy, flatten):
    conf = tmp_path / "conf.yml"
    conf.write_text(YAML.format(policy=policy, flatten=flatten))
    cmd = [sys.executable, "-m", "rl_zoo3.train", "--algo", "ppo", "--env", "SpreadBias-v0"]
    cmd += ["--gym-packages", "penguin_envs", "--conf-file", str(conf), "-f", str(tmp_path / "logs")]
    cmd += ["--seed", "0", "--eval-freq", "-1", "--log-interval", "1"]
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    result = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    # 2 copies x 3 agents = 6 slots: SB3 counts 6 agent-steps per step and logs per-agent returns
    assert "total_timesteps | 150" in result.stdout
    assert "ep_len_mean     | 10" in result.stdout
    model = tmp_path / "logs" / "ppo" / "SpreadBias-v0_1" / "SpreadBias-v0.zip"
    assert model.exists()
    with zipfile.ZipFile(model) as archive:
        data = archive.read("data").decode()
    assert '"n_envs": 6' in data
