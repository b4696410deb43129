"""bench/single_member_update.py on a tiny budget: both sides train the same member and report comparable times."""

from __future__ import annotations

import json
from pathlib import Path

BENCH = Path(__file__).resolve().parents[1] / "bench" / "single_member_update.py"


def test_it_times_sb3_train_and_the_fused_update_on_one_member(load_script, monkeypatch, capsys) -> None:
    monkeypatch.syspath_prepend(str(BENCH.parent))  # as when run from the command line: the sibling bench imports
    bench = load_script(BENCH)
    out = bench.main(["--steps", "3", "--repeats", "2", "--prefill", "300", "--buffer", "2000", "--batch-sizes", "32"])
    side = out["batch_32"]
    assert len(side["all_ms"]["sb3_train"]) == len(side["all_ms"]["fused"]) == 2
    assert side["sb3_train_ms"] > 0 and side["fused_ms"] > 0
    assert abs(side["ratio"] - side["sb3_train_ms"] / side["fused_ms"]) < 1e-9
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["batch_32"]["ratio"] == side["ratio"]
