"""bench/sample_efficiency.py without training: its time-to-front summary, and a missing peer refused before any job."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "bench" / "sample_efficiency.py"


def write_job(out: Path, side: str, variant: str, seed: int, **fields) -> None:
    row = dict(side=side, variant=variant, seed=seed, env_steps=60_000, per_s=1.0, front=[[0.0, 0.0]], **fields)
    (out / f"{side}-{variant}-s{seed}.json").write_text(json.dumps(row))


def test_time_ratio_is_our_first_evaluation_at_the_peers_mean_final_hypervolume(load_script, tmp_path, capsys) -> None:
    bench = load_script(BENCH)
    ours, peer = "ours:default@batched-seqwarmup", "peer:default"
    variant = bench.resolve_alias(ours)[5:]
    # Our curves: [env steps, wall seconds, hypervolume] after each turn; the peer's final fronts average to 150.
    write_job(tmp_path, "ours", variant, 0, hypervolume=300.0, wall_s=400.0,
              curve=[[100, 100.0, 50.0], [200, 200.0, 160.0], [300, 300.0, 120.0], [400, 400.0, 300.0]])  # fmt: skip
    write_job(tmp_path, "ours", variant, 1, hypervolume=200.0, wall_s=400.0,
              curve=[[100, 100.0, 10.0], [200, 200.0, 90.0], [300, 300.0, 150.0], [400, 400.0, 200.0]])  # fmt: skip
    write_job(tmp_path, "peer", "default", 0, hypervolume=100.0, wall_s=1000.0)
    write_job(tmp_path, "peer", "default", 1, hypervolume=200.0, wall_s=1000.0)
    args = type("Args", (), dict(out=str(tmp_path), seeds=[0, 1], env="mo-halfcheetah-v5"))()
    out = bench.summary([bench.resolve_alias(ours), peer], args)
    assert out["time_to_peer_hypervolume_s"] == [200.0, 300.0]  # seed 0 drops below it later: the first reach counts
    assert out["time_ratio"] == pytest.approx(250.0 / 1000.0)
    assert out["ratio"] == pytest.approx(250.0 / 150.0)
    write_job(tmp_path, "ours", variant, 1, hypervolume=100.0, wall_s=400.0, curve=[[400, 400.0, 100.0]])
    assert "time_ratio" not in bench.summary([bench.resolve_alias(ours), peer], args)  # one seed never reaches it


def test_a_peer_run_without_morl_baselines_is_refused_before_any_job(load_script, tmp_path, monkeypatch, capsys) -> None:
    bench = load_script(BENCH)
    find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "morl_baselines" else find_spec(name, *a)
    )
    monkeypatch.setattr(bench.subprocess, "Popen", lambda *a, **k: pytest.fail("a job was started"))
    out = tmp_path / "never"
    monkeypatch.setattr(sys, "argv", ["sample_efficiency.py", "--runs", "ours:default", "peer:default", "--out", str(out)])
    with pytest.raises(SystemExit) as stop:
        bench.main()
    assert stop.value.code == 2
    assert "morl-baselines is not installed; pip install -e '.[bench]'" in capsys.readouterr().err
    assert not out.exists()


def test_summary_only_reads_the_finished_jobs_and_runs_none(load_script, tmp_path, monkeypatch, capsys) -> None:
    bench = load_script(BENCH)
    variant = bench.resolve_alias("ours:default")[5:]
    for seed in (0, 1, 2):
        write_job(tmp_path, "ours", variant, seed, hypervolume=10.0 * (seed + 1), wall_s=10.0, curve=[[1, 5.0, 40.0]])
    write_job(tmp_path, "peer", "default", 0, hypervolume=40.0, wall_s=50.0)  # the peer's seeds 1 and 2 never ran
    monkeypatch.setattr(bench.subprocess, "Popen", lambda *a, **k: pytest.fail("a job was started"))
    argv = ["sample_efficiency.py", "--seeds", "0", "1", "2", "--out", str(tmp_path), "--summary-only"]
    monkeypatch.setattr(sys, "argv", argv)
    bench.main()
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out["runs"][f"ours:{variant}"]["seeds"] == [0, 1, 2] and out["runs"]["peer:default"]["seeds"] == [0]
    assert out["ratio"] == pytest.approx(20.0 / 40.0)
    assert out["time_ratio"] == pytest.approx(5.0 / 50.0)
