"""SIGKILL a tiny run at chosen moments (before its first checkpoint, mid-session, between a session and the next
checkpoint) and resume it: every label is asked once, at the step an uninterrupted run asks it, and the learning curve
never goes back."""

from __future__ import annotations

import csv
import json
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_lemur.preferences import PreferenceDataset
from sb3_lemur.train import main as train_main

ENV_ID = "mo-two-goal-point-v0"
ROOT = Path(__file__).resolve().parents[1]
# No pre-training: the first session comes at step 200 (the first turn with segments), the second at 600; a checkpoint
# at 400 and 800. So a kill at the first save leaves labels on disk and no checkpoint.
PARAMS = ["n_timesteps:800", "explorer_steps:0", "buffer_size:3000", "segment_length:10", "queries_per_session:10",
          "total_queries:20", "feedback_interval:400", "checkpoint_freq:400", "population.pop_size:2",
          "population.exchange_every:200", "member.batch_size:32", "member.net_arch:[16]",
          "reward_model.hidden_sizes:[16]", "reward_model.epochs_first:3", "reward_model.epochs_update:2"]  # fmt: skip
SESSION_STEPS = [200] * 10 + [600] * 10
# Runs train in a subprocess that SIGKILLs itself at KILL_AT: "save:<n>" on entering the n-th checkpoint write,
# "label:<teacher>:<step>" when that teacher is asked at that step (its session's other teachers may be done).
KILLER = """
import os, signal, sys
from sb3_lemur import lemur
from sb3_lemur.preferences.teachers import ScriptedTeacher
from sb3_lemur.train import main
kind, *where = sys.argv[1].split(":")
if kind == "save":
    calls, save = [0], lemur.LEMUR.save
    def killing_save(self, *args, **kwargs):
        calls[0] += 1
        if calls[0] == int(where[0]):
            os.kill(os.getpid(), signal.SIGKILL)
        return save(self, *args, **kwargs)
    lemur.LEMUR.save = killing_save
elif kind == "label":
    label = ScriptedTeacher.label
    def killing_label(self, first, second, step, *args, **kwargs):
        if self.name == where[0] and step == int(where[1]):
            os.kill(os.getpid(), signal.SIGKILL)
        return label(self, first, second, step, *args, **kwargs)
    ScriptedTeacher.label = killing_label
main(sys.argv[2:])
"""


def run_train(log_dir: Path, kill_at: str) -> subprocess.CompletedProcess:
    argv = ["--env", ENV_ID, "-f", str(log_dir), "--verbose", "0", "--no-plots", "--threads", "1", "-params", *PARAMS]
    return subprocess.run([sys.executable, "-c", KILLER, kill_at, *argv], cwd=ROOT, capture_output=True, timeout=600)


def label_record(run_dir: Path) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    out = {}
    for name in ("A", "B"):
        dataset = PreferenceDataset.open(run_dir / "preferences" / name)
        out[name] = (np.asarray(dataset.steps), np.asarray(dataset.labels))
    return out


def curve(run_dir: Path) -> list[int]:
    with open(run_dir / "progress.csv", newline="") as handle:
        return [int(float(row["population/env_steps"])) for row in csv.DictReader(handle)]


@pytest.fixture(scope="module")
def reference(tmp_path_factory) -> Path:
    log_dir = tmp_path_factory.mktemp("reference")
    done = run_train(log_dir, "none")
    assert done.returncode == 0, done.stderr.decode()[-2000:]
    return log_dir / "lemur" / f"{ENV_ID}_1"


@pytest.mark.parametrize(
    ("kill_at", "checkpointed"),
    [("save:1", False), ("label:B:600", True), ("save:2", True)],
    ids=["before-first-checkpoint", "mid-session", "after-session-before-checkpoint"],
)
def test_a_killed_run_resumes_and_asks_every_label_once_at_its_step(
    tmp_path: Path, reference: Path, kill_at: str, checkpointed: bool, capsys
) -> None:
    killed = run_train(tmp_path, kill_at)
    assert killed.returncode == -signal.SIGKILL, killed.stderr.decode()[-2000:]
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    assert (run_dir / "checkpoint").exists() == checkpointed
    before = label_record(run_dir)
    assert len(before["A"][0]) > 0  # labels were on disk when it died
    if checkpointed:  # the checkpoint holds the time spent up to it, so the resumed run's wall time counts it
        saved_wall_time = json.loads((run_dir / "checkpoint" / "lemur.json").read_text())["wall_time_s"]
        assert saved_wall_time > 0

    threads = th.get_num_threads()
    try:
        results = train_main(["--resume", str(run_dir), "--verbose", "0", "--no-plots"])
    finally:
        th.set_num_threads(threads)
    if not checkpointed:
        assert "restarting it from the beginning" in capsys.readouterr().out

    after, expected = label_record(run_dir), label_record(reference)
    for name in ("A", "B"):
        np.testing.assert_array_equal(after[name][0], SESSION_STEPS)  # each session's labels, at its own step, once
        np.testing.assert_array_equal(after[name][0], expected[name][0])
        np.testing.assert_array_equal(after[name][1][: len(before[name][1])], before[name][1])  # nothing lost
    if not checkpointed:  # a restart from the beginning replays the uninterrupted run exactly
        for name in ("A", "B"):
            np.testing.assert_array_equal(after[name][1], expected[name][1])
    assert results["env_steps"] == 800 and results["queries_per_teacher"] == {"A": 20, "B": 20}
    if checkpointed:
        assert results["wall_time_s"] > saved_wall_time
    assert curve(run_dir) == curve(reference)  # rows of lost work dropped: the plot equals the uninterrupted one's


def test_n_on_a_finished_run_is_refused_below_its_steps(reference: Path, capsys) -> None:
    with pytest.raises(SystemExit) as raised:
        train_main(["--resume", str(reference), "-n", "600", "--verbose", "0", "--no-plots"])
    err = capsys.readouterr().err
    assert raised.value.code == 2 and "-n 600 is below the 800 MORL steps" in err, err


@pytest.mark.parametrize("damage", ["truncate", "flip"])
def test_a_damaged_checkpoint_is_named_and_the_previous_one_is_used(tmp_path: Path, reference: Path, damage: str) -> None:
    import shutil
    import warnings

    from sb3_lemur.config import ConfigError
    from sb3_lemur.lemur import LEMUR

    run_dir = tmp_path / "run"
    shutil.copytree(reference, run_dir)
    assert (run_dir / "checkpoint.prev" / "lemur.json").exists()  # the previous checkpoint is kept, not deleted
    victim = run_dir / "checkpoint" / "buffer.pkl"
    data = bytearray(victim.read_bytes())
    victim.write_bytes(
        bytes(data[: len(data) // 2]) if damage == "truncate" else bytes(data[:100]) + b"\x00" + bytes(data[101:])
    )
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        lemur = LEMUR.load(run_dir, log_formats=["csv"], verbose=0)
    message = " ".join(str(w.message) for w in caught)
    assert f"{victim}" in message and "trying the previous checkpoint" in message, message
    assert lemur.num_timesteps == 800 and lemur.queries_used() == {"A": 20, "B": 20}
    assert list(run_dir.glob("checkpoint.corrupt-*"))  # the damaged folder is kept aside, never rotated into .prev
    # With every checkpoint damaged, the error names the run and what is wrong with each.
    prev_buffer = run_dir / "checkpoint.prev" / "buffer.pkl"
    prev_buffer.write_bytes(prev_buffer.read_bytes()[:10])
    with pytest.raises(ConfigError, match="no intact checkpoint in .*buffer.pkl is 10 bytes"), warnings.catch_warnings():
        warnings.simplefilter("ignore")
        LEMUR.load(run_dir, log_formats=["csv"], verbose=0)
