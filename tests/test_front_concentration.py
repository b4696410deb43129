"""experiments/front_concentration.py: the share of a front's hypervolume that its best single policy holds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "front_concentration.py"


def test_a_wide_front_is_shared_and_a_point_like_one_is_held_by_one_policy(load_script) -> None:
    script = load_script(SCRIPT)
    wide = script.concentration([[4.0, 1.0], [1.0, 4.0], [3.0, 3.0]], [0.0, 0.0])
    assert np.isclose(wide["hypervolume"], 9.0 + 1.0 + 1.0) and np.isclose(wide["best_single"], 9.0)
    assert np.isclose(wide["share"], 9 / 11)
    narrow = script.concentration([[3.0, 3.0], [3.1, 2.9]], [0.0, 0.0])
    assert narrow["share"] > 0.95 and narrow["policies"] == 2


def test_it_reads_both_fronts_and_the_own_evaluations(tmp_path, capsys, load_script) -> None:
    run = tmp_path / "run"
    run.mkdir()
    results = {"ref_point": [0.0, 0.0], "front": [[2.0, 2.0], [4.0, 1.0]], "final_members": {"front": [[2.0, 2.0]]}}
    (run / "results.json").write_text(json.dumps(results))
    (run / "progress.csv").write_text("population/env_steps,validation/hypervolume\n5000,\n60000,4.5\n100000,7.0\n")
    load_script(SCRIPT).main([str(run), "--steps", "60000", "100000", "150000"])
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])[str(run)]
    assert summary["final_members"]["share"] == 1.0
    assert np.isclose(summary["policy_set"]["hypervolume"], 6.0) and np.isclose(summary["policy_set"]["share"], 4 / 6)
    assert summary["own_evaluation"] == {"60000": 4.5, "100000": 7.0}
