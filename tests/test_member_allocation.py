"""experiments/member_allocation.py: each member's own env steps after a point in the run, and its final return."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "member_allocation.py"

HEADER = (
    "population/env_steps,train/member_0/own_env_steps,train/member_1/own_env_steps,"
    "validation/member_0/gt_teacher_A_return,validation/member_1/gt_teacher_A_return\n"
)


def write_run(path: Path, rows: str) -> Path:
    path.mkdir()
    (path / "progress.csv").write_text(HEADER + rows)
    return path


def test_turns_give_steps_to_some_members_and_spreading_gives_them_to_all(tmp_path, capsys, load_script) -> None:
    # After 10k (the first evaluation from 8k on): sequentially member 1 gets the whole 10k-step turn; batched, the
    # two share the same steps.
    sequential = write_run(tmp_path / "sequential", "5000,5000,0,-50,0\n10000,5000,5000,-40,-30\n20000,5000,15000,-40,700\n")
    batched = write_run(tmp_path / "batched", "5000,2500,2500,-50,-50\n10000,5000,5000,-20,-30\n20000,10000,10000,150,200\n")
    out = load_script(SCRIPT).main([str(sequential), str(batched), "--after", "8000", "--runs-above", "300"])
    assert out[str(sequential)]["after"] == 10000 and out[str(sequential)]["end"] == 20000
    assert [m["own_steps_after"] for m in out[str(sequential)]["members"]] == [0, 10000]
    assert [m["own_steps_after"] for m in out[str(batched)]["members"]] == [5000, 5000]
    assert out[str(sequential)]["members_above"] == 1 and out[str(batched)]["members_above"] == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == json.loads(json.dumps(out))


def test_a_run_without_the_columns_or_the_teacher_is_refused_with_the_reason(tmp_path, load_script) -> None:
    script = load_script(SCRIPT)
    old = tmp_path / "old"
    old.mkdir()
    (old / "progress.csv").write_text("population/env_steps,validation/hypervolume\n5000,1.0\n")
    with pytest.raises(ValueError, match="own_env_steps"):
        script.allocation(old / "progress.csv", 40000, "A", 300.0)
    run = write_run(tmp_path / "run", "5000,5000,0,-50,0\n")
    with pytest.raises(ValueError, match="teacher's name 'B'"):
        script.allocation(run / "progress.csv", 40000, "B", 300.0)
    with pytest.raises(ValueError, match="at or after 9000"):
        script.allocation(run / "progress.csv", 9000, "A", 300.0)
