"""`coghp eval` refuses a policy whose actions are not finite instead of feeding NaN to MuJoCo (issue 35)."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coghp_core.cli import main
from coghp_core.errors import CheckpointError
from coghp_core.evaluate import evaluate
from coghp_core.policy_format import read_policy, write_policy


@pytest.fixture
def nan_policy(tiny_policy_dir: Path, tmp_path: Path) -> Path:
    """The tiny policy with its goal encoder scaled to overflow: every action it computes is NaN."""
    meta, state = read_policy(tiny_policy_dir)
    state = {k: v * 1e38 if k == "goal_rep.mlp.net.0.weight" else v for k, v in state.items()}
    return write_policy(tmp_path / "nan-policy", meta, state)


def test_evaluate_stops_at_the_first_non_finite_action():
    calls = []

    def act(obs, goals):
        calls.append(1)
        actions = np.zeros((len(obs), 2), np.float32)
        if len(calls) == 3:
            actions[0, 1] = np.nan
        return {"actions": actions}

    with pytest.raises(CheckpointError, match=r"actions are not finite \(NaN or inf\) at step 2 of task 1"):
        evaluate(act, "pointmaze-medium-navigate-v0", tasks=[1], episodes=2, threads=1, show_progress=False)
    assert len(calls) == 3


def test_coghp_eval_of_a_nan_policy_exits_2_with_one_line(nan_policy, tmp_path, capsys):
    out = tmp_path / "eval.json"
    assert main(["eval", str(nan_policy), "--episodes", "1", "--tasks", "1", "--threads", "1",
                 "--json", str(out)]) == 2
    err = capsys.readouterr().err  # after the progress bar's own output on stderr
    message = err[err.index("coghp eval: error: "):].strip()
    assert message.startswith("coghp eval: error: the policy's actions are not finite (NaN or inf) at step 0 of "
                              "task 1") and "\n" not in message and "Traceback" not in err
    assert not out.exists()  # no 0.0 % result written
