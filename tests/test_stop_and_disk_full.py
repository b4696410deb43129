"""SIGINT / SIGTERM a tiny run at a stage picked by a trigger (an env step of the explorer or a member, a teacher's
labels, a checkpoint write), or make a checkpoint write fail as on a full disk, and resume it: the run ends with one
line and its documented exit status, and the resumed run asks every label at the uninterrupted run's step and ends at
its env steps."""

from __future__ import annotations

import csv
import errno
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch as th

from sb3_lemur.preferences import PreferenceDataset
from sb3_lemur.stopping import STOPPED_EXIT, WRITE_ERROR_EXIT
from sb3_lemur.train import main as train_main

ENV_ID = "mo-two-goal-point-v0"
ROOT = Path(__file__).resolve().parents[1]
# As tests/test_kill_and_resume.py: no pre-training, sessions at steps 200 and 600, checkpoints at 400 and 800.
# The sequential engine (the shipped env's default is batched; its own case is below): one callback step is one env step.
PARAMS = ["population.engine:sequential", "n_timesteps:800", "explorer_steps:0", "buffer_size:3000",
          "segment_length:10", "queries_per_session:10",
          "total_queries:20", "feedback_interval:400", "checkpoint_freq:400", "population.pop_size:2",
          "population.exchange_every:200", "member.batch_size:32", "member.net_arch:[16]",
          "reward_model.hidden_sizes:[16]", "reward_model.epochs_first:3", "reward_model.epochs_update:2",
          "eval_episodes:1"]  # fmt: skip
SESSION_STEPS = [200] * 10 + [600] * 10
# With 300 pre-training steps (checkpointed every 200): the first session at MORL step 0, the second at 400.
EXPLORER_PARAMS = [*PARAMS, "explorer_steps:300", "checkpoint_freq:200", "explorer.learning_starts:50",
                   "explorer.net_arch:[16]", "explorer.batch_size:32"]  # fmt: skip
EXPLORER_SESSION_STEPS = [0] * 10 + [400] * 10
# The run sends itself SIGNAL (once, or "twice") at TRIGGER: "step:<n>" at the n-th env step of any SB3 learn (the
# explorer's, then the members'), "label:<teacher>:<step>" when that teacher is asked at that step, "save:<n>" on
# entering the n-th checkpoint write; "enospc:<n>" makes the n-th checkpoint write fail as on a full disk, half-way
# through its buffer file.
TRIGGER = """
import errno, os, signal, sys
from sb3_lemur import lemur, runner, stopping
from sb3_lemur.preferences.teachers import ScriptedTeacher
from sb3_lemur.train import main
kind, *where = sys.argv[1].split(":")
signum = getattr(signal, sys.argv[2])
times = 2 if sys.argv[3] == "twice" else 1
def send():
    for _ in range(times):
        os.kill(os.getpid(), signum)
calls = [0]
if kind == "step":
    on_step = stopping.StopAtSafePoint._on_step
    def signalling_on_step(self):
        calls[0] += 1
        if calls[0] == int(where[0]):
            send()
        return on_step(self)
    stopping.StopAtSafePoint._on_step = signalling_on_step
elif kind == "label":
    label = ScriptedTeacher.label
    def signalling_label(self, first, second, step, *args, **kwargs):
        if self.name == where[0] and step == int(where[1]):
            send()
        return label(self, first, second, step, *args, **kwargs)
    ScriptedTeacher.label = signalling_label
elif kind == "save":
    save = lemur.LEMUR.save
    def signalling_save(self, *args, **kwargs):
        calls[0] += 1
        if calls[0] == int(where[0]):
            send()
        return save(self, *args, **kwargs)
    lemur.LEMUR.save = signalling_save
elif kind == "enospc":
    save_to_pkl = runner.save_to_pkl
    def full_disk_save_to_pkl(path, obj, *args, **kwargs):
        calls[0] += 1
        if calls[0] == int(where[0]):
            with open(path, "wb") as handle:
                handle.write(b"x" * 4096)
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        return save_to_pkl(path, obj, *args, **kwargs)
    runner.save_to_pkl = full_disk_save_to_pkl
elif kind == "labelfull":
    from sb3_lemur.preferences.datasets import PreferenceDataset
    append = PreferenceDataset.append
    def full_disk_append(self, first, second, labels, step, *args, **kwargs):
        if self.teacher_name == where[0] and step == int(where[1]):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))  # as a write() to a full disk: no file name
        return append(self, first, second, labels, step, *args, **kwargs)
    PreferenceDataset.append = full_disk_append
main(sys.argv[4:])
"""


def run_train(log_dir: Path, trigger: str, params: list[str], signal_name: str = "SIGINT", times: str = "once"):
    argv = ["--env", ENV_ID, "-f", str(log_dir), "--verbose", "0", "--no-plots", "--threads", "1", "-params", *params]
    command = [sys.executable, "-c", TRIGGER, trigger, signal_name, times, *argv]
    return subprocess.run(command, cwd=ROOT, capture_output=True, timeout=600, text=True)


def label_steps(run_dir: Path) -> dict[str, np.ndarray]:
    return {name: np.asarray(PreferenceDataset.open(run_dir / "preferences" / name).steps) for name in ("A", "B")}


def resume(run_dir: Path) -> dict:
    threads = th.get_num_threads()
    try:
        return train_main(["--resume", str(run_dir), "--verbose", "0", "--no-plots"])
    finally:
        th.set_num_threads(threads)


def curve(run_dir: Path) -> list[int]:
    with open(run_dir / "progress.csv", newline="") as handle:
        return [int(float(row["population/env_steps"])) for row in csv.DictReader(handle)]


def assert_finishes_as_uninterrupted(run_dir: Path, sessions: list[int]) -> None:
    results = resume(run_dir)
    for name, steps in label_steps(run_dir).items():
        np.testing.assert_array_equal(steps, sessions, err_msg=name)  # each label once, at its session's step
    assert results["env_steps"] == 800 and results["queries_per_teacher"] == {"A": 20, "B": 20}
    assert curve(run_dir) == [200, 400, 600, 800]  # one row per whole MORL turn, as an uninterrupted run logs


@pytest.mark.parametrize(
    ("trigger", "signal_name", "params", "step", "sessions"),
    [
        ("step:350", "SIGINT", PARAMS, 350, SESSION_STEPS),
        ("label:B:600", "SIGTERM", PARAMS, 600, SESSION_STEPS),
        pytest.param("save:1", "SIGTERM", PARAMS, 400, SESSION_STEPS, marks=pytest.mark.slow),
        ("step:120", "SIGTERM", EXPLORER_PARAMS, 0, EXPLORER_SESSION_STEPS),
        # the batched engine steps every member's env at once: one callback step is pop_size env steps
        ("step:225", "SIGINT", [*PARAMS, "population.engine:batched", "population.warmup_turns:0"], 450, SESSION_STEPS),
    ],
    ids=["member-env-step", "feedback-session", "checkpoint-write", "explorer-env-step", "batched-population"],
)
def test_a_signal_stops_the_run_at_a_safe_point_with_a_checkpoint_and_one_line(
    tmp_path: Path, trigger: str, signal_name: str, params: list[str], step: int, sessions: list[int]
) -> None:
    stopped = run_train(tmp_path, trigger, params, signal_name)
    assert stopped.returncode == STOPPED_EXIT, stopped.stderr[-3000:]
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    last = stopped.stderr.strip().splitlines()[-1]
    assert last.startswith(f"stopped by {signal_name} at MORL step {step}"), stopped.stderr[-3000:]
    assert f"continue with: python -m sb3_lemur.train --resume {run_dir}" in last
    assert "Traceback" not in stopped.stderr
    state = (run_dir / "checkpoint" / "lemur.json").read_text()
    assert f'"num_timesteps": {step}' in state
    if trigger.startswith("step:120"):
        assert '"explorer_timesteps": 120' in state  # stopped mid pre-training, after its 120th env step
    assert_finishes_as_uninterrupted(run_dir, sessions)


def test_a_second_signal_exits_at_once_and_the_run_resumes_from_its_last_checkpoint(tmp_path: Path) -> None:
    stopped = run_train(tmp_path, "step:500", PARAMS, "SIGINT", times="twice")
    assert stopped.returncode == 128 + signal.SIGINT, stopped.stderr[-3000:]
    assert "SIGINT again: exiting at once" in stopped.stderr
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    assert '"num_timesteps": 400' in (run_dir / "checkpoint" / "lemur.json").read_text()  # no new checkpoint
    assert_finishes_as_uninterrupted(run_dir, SESSION_STEPS)


def test_a_full_disk_gives_one_line_keeps_the_previous_checkpoint_and_the_labels_and_resumes(tmp_path: Path) -> None:
    # The second checkpoint write (MORL step 800, after both sessions) fails half-way through its buffer file.
    failed = run_train(tmp_path, "enospc:2", PARAMS)
    assert failed.returncode == WRITE_ERROR_EXIT, failed.stderr[-3000:]
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    line = failed.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: cannot write a checkpoint in {run_dir}: No space left on device (ENOSPC)"), line
    assert "bytes" in line and "(MORL step 400) and every label are intact" in line, line
    assert line.endswith(f"then: python -m sb3_lemur.train --resume {run_dir}"), line
    assert "Traceback" not in failed.stderr
    assert not (run_dir / "checkpoint.tmp").exists()  # the half-written folder is gone, its space freed
    assert '"num_timesteps": 400' in (run_dir / "checkpoint" / "lemur.json").read_text()  # the previous one, intact
    np.testing.assert_array_equal(label_steps(run_dir)["A"], SESSION_STEPS)  # every label of both sessions kept
    assert_finishes_as_uninterrupted(run_dir, SESSION_STEPS)


def test_a_label_that_cannot_be_written_gives_one_line_and_the_run_resumes(tmp_path: Path) -> None:
    failed = run_train(tmp_path, "labelfull:B:600", PARAMS)
    assert failed.returncode == WRITE_ERROR_EXIT, failed.stderr[-3000:]
    run_dir = tmp_path / "lemur" / f"{ENV_ID}_1"
    line = failed.stderr.strip().splitlines()[-1]
    assert line.startswith(f"error: cannot write in {run_dir}: No space left on device (ENOSPC)"), line
    assert line.endswith(f"then: python -m sb3_lemur.train --resume {run_dir}") and "Traceback" not in failed.stderr
    steps = label_steps(run_dir)
    assert steps["A"].tolist() == SESSION_STEPS and steps["B"].tolist() == SESSION_STEPS[:10]  # A's were stored
    assert_finishes_as_uninterrupted(run_dir, SESSION_STEPS)


def test_a_stale_checkpoint_tmp_is_removed_on_the_next_start(tmp_path: Path) -> None:
    from sb3_lemur.write_errors import clean_stale

    run_dir = tmp_path / "run"
    (run_dir / "checkpoint.tmp" / "population").mkdir(parents=True)
    (run_dir / "checkpoint.tmp" / "buffer.pkl").write_bytes(b"half")
    (run_dir / "results.json.tmp").write_text("{")
    (run_dir / "checkpoint").mkdir()
    removed = clean_stale(run_dir)
    assert sorted(p.name for p in removed) == ["checkpoint.tmp", "results.json.tmp"]
    assert (run_dir / "checkpoint").is_dir() and not (run_dir / "checkpoint.tmp").exists()


def test_a_run_started_in_a_folder_with_a_stale_checkpoint_tmp_removes_it(tmp_path: Path) -> None:
    from sb3_lemur.config import load_zoo_config
    from sb3_lemur.lemur import LEMUR

    run_dir = tmp_path / "run"
    (run_dir / "checkpoint.tmp").mkdir(parents=True)
    (run_dir / "checkpoint.tmp" / "buffer.pkl").write_bytes(b"x" * 100)
    LEMUR(ENV_ID, load_zoo_config("lemur", ENV_ID, None, PARAMS), run_dir, log_formats=["csv"], verbose=0)
    assert not (run_dir / "checkpoint.tmp").exists()


def test_short_free_space_warns_names_the_folder_and_training_goes_on(
    tmp_path: Path, monkeypatch, capsys, one_torch_thread
) -> None:
    import shutil

    from sb3_lemur import write_errors
    from sb3_lemur.config import load_zoo_config
    from sb3_lemur.lemur import LEMUR

    params = [p for p in PARAMS if not p.startswith(("n_timesteps", "checkpoint_freq"))]
    params += ["n_timesteps:600", "checkpoint_freq:200"]
    run_dir = tmp_path / "run"
    lemur = LEMUR(ENV_ID, load_zoo_config("lemur", ENV_ID, None, params), run_dir, log_formats=["csv"], verbose=0)
    real = shutil.disk_usage
    monkeypatch.setattr(write_errors.shutil, "disk_usage", lambda path: real(path)._replace(free=1000))
    lemur.learn()  # checkpoints due at 200 (the first: nothing to compare with), 400 and 600, then the final one
    err = capsys.readouterr().err
    assert f"only 1000 bytes free in {run_dir}" in err and "this checkpoint is skipped" in err, err
    assert lemur.num_timesteps == 600  # training went on to the end
    assert '"num_timesteps": 600' in (run_dir / "checkpoint" / "lemur.json").read_text()  # the final one is written
    assert '"num_timesteps": 200' in (run_dir / "checkpoint.prev" / "lemur.json").read_text()  # 400, 600 skipped


@pytest.mark.parametrize("code", [errno.EROFS, errno.EACCES, errno.EDQUOT])
def test_other_refused_writes_name_the_folder_and_keep_the_checkpoint(tmp_path: Path, code: int) -> None:
    from sb3_lemur.run_store import RunStore
    from sb3_lemur.write_errors import CheckpointWriteError

    store = RunStore(tmp_path)
    store.write(lambda folder: (folder / "a.bin").write_bytes(b"1" * 5000) and {"num_timesteps": 7})

    def refused(folder: Path) -> dict:
        (folder / "a.bin").write_bytes(b"2" * 100)
        raise OSError(code, "refused", str(folder / "b.bin"))

    with pytest.raises(CheckpointWriteError) as raised:
        store.write(refused)
    line = raised.value.line()
    assert f"cannot write a checkpoint in {tmp_path}" in line and errno.errorcode[code] in line, line
    assert "about 5" in line and "(MORL step 7)" in line, line  # the last checkpoint's size, at least
    assert not (tmp_path / "checkpoint.tmp").exists()
    assert (tmp_path / "checkpoint" / "a.bin").read_bytes() == b"1" * 5000


@pytest.mark.slow  # about a minute: a train stopped, then resumed, and a second one run in full
def test_a_signal_to_the_experiment_runner_stops_its_running_train_with_a_checkpoint_and_starts_no_other(
    tmp_path: Path,
) -> None:
    import time

    import yaml

    from sb3_lemur import experiment

    file = tmp_path / "stop.yml"
    file.write_text(yaml.safe_dump({"seeds": [0, 1], "runs": [{"algo": "lemur", "env": ENV_ID, "params": PARAMS,
                                                             "name": "tiny"}]}))  # fmt: skip
    log = tmp_path / "logs"
    runner = subprocess.Popen(
        [sys.executable, "-m", "sb3_lemur.experiment", str(file), "-f", str(log), "--max-procs", "1"],
        cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    run_dirs = [log / "tiny" / f"seed_{seed}" / "lemur" / f"{ENV_ID}_1" for seed in (0, 1)]
    deadline = time.monotonic() + 300
    while not (run_dirs[0] / "checkpoint" / "lemur.json").exists() and time.monotonic() < deadline:
        time.sleep(0.2)  # its first train is past its first checkpoint (MORL step 400)
    runner.send_signal(signal.SIGTERM)  # what a scheduler sends before it preempts the job
    out, err = runner.communicate(timeout=300)
    assert runner.returncode == STOPPED_EXIT, err[-3000:]
    assert f"continue with: python -m sb3_lemur.experiment {file} -f {log}" in err.strip().splitlines()[-1], err
    assert "0 failed, 2 stopped" in out, out
    state = (run_dirs[0] / "checkpoint" / "lemur.json").read_text()
    assert '"num_timesteps": 4' in state or '"num_timesteps": 5' in state  # stopped where it was, checkpointed
    assert "stopped by SIGTERM at MORL step" in (log / "tiny" / "seed_0" / experiment.STDOUT_LOG).read_text()
    assert not run_dirs[1].exists()  # the queued run did not start

    threads = th.get_num_threads()
    try:
        outcomes = experiment.main([str(file), "-f", str(log), "--max-procs", "1"])
    finally:
        th.set_num_threads(threads)
    assert [o.status for o in outcomes] == ["resumed", "done"]
    for run_dir in run_dirs:
        for name, steps in label_steps(run_dir).items():
            np.testing.assert_array_equal(steps, SESSION_STEPS, err_msg=f"{run_dir} {name}")
        assert '"env_steps": 800' in (run_dir / "results.json").read_text()


def test_the_labelling_server_stops_only_once_the_answer_being_stored_is_on_disk(tmp_path: Path, monkeypatch) -> None:
    import json
    import threading
    import time
    import urllib.request

    pytest.importorskip("flask")
    from sb3_lemur.human.server import LabellingServer
    from sb3_lemur.human.teacher import HumanTeacher
    from sb3_lemur.preferences.datasets import PreferenceDataset as Dataset
    from sb3_lemur.preferences.segments import SegmentBatch

    obs = np.zeros((1, 4, 2), np.float32)
    teacher = HumanTeacher("alice", [0.5, 0.5], lease_timeout_s=60.0, min_view_s=0.0)
    teacher.attach(Dataset.open_or_create(tmp_path / "alice", "alice", 2, 2, 4))
    teacher.enqueue(SegmentBatch(obs, obs, obs), SegmentBatch(obs + 1, obs, obs + 1), step=3)
    storing = threading.Event()
    append = Dataset.append

    def slow_append(self, *args, **kwargs):  # a slow disk: the label is half-way to it when the stop comes
        storing.set()
        time.sleep(1.0)
        return append(self, *args, **kwargs)

    monkeypatch.setattr(Dataset, "append", slow_append)
    server = LabellingServer([teacher]).start()
    # The page's protocol: lease the query, deliver both clips to the tab, report them shown; then it can be answered.
    base = f"http://127.0.0.1:{server.port}"
    urllib.request.urlopen(f"{base}/api/next?token={teacher.token}", timeout=30).read()
    for side in "01":
        teacher.clip_sent(0, side, None)
    shown = urllib.request.Request(f"{base}/api/shown?token={teacher.token}", json.dumps({"query_id": 0}).encode(),
                                   {"Content-Type": "application/json"})  # fmt: skip
    urllib.request.urlopen(shown, timeout=30).read()
    url = f"{base}/api/answer?token={teacher.token}"
    request = urllib.request.Request(url, json.dumps({"query_id": 0, "label": 1}).encode(),
                                     {"Content-Type": "application/json"})  # fmt: skip
    answering = threading.Thread(target=lambda: urllib.request.urlopen(request, timeout=30).read(), daemon=True)
    answering.start()
    assert storing.wait(30)
    server.stop()
    assert len(Dataset.open(tmp_path / "alice")) == 1  # stored in full before stop returned
    answering.join(30)


def test_a_single_learner_turn_cut_short_is_left_unfinished_and_the_next_call_finishes_it() -> None:
    """Envelope's and FPbRL's populations (one SB3 learner): a turn a callback stopped is not evaluated or logged."""
    from sb3_lemur.populations import PopulationBase

    class Learner:  # collects at most 30 env steps per learn, as if a callback stopped it there
        num_timesteps = 0

        def learn(self, steps: int, **kwargs) -> None:
            self.num_timesteps += min(steps, 30)

    population = PopulationBase.__new__(PopulationBase)
    population.num_timesteps, population.train_seconds, population.iteration = 0, 0.0, 0
    calls: list[str] = []
    population.evaluate = lambda: calls.append("evaluate")  # type: ignore[method-assign]
    population.log = lambda: calls.append("log")  # type: ignore[method-assign]
    learner = Learner()
    assert population._single_learner_turn(learner, 50) is False  # type: ignore[arg-type]
    assert population.num_timesteps == 30 and calls == [] and population.iteration == 0
    assert population._single_learner_turn(learner, 20) is True  # type: ignore[arg-type]
    assert population.num_timesteps == 50 and calls == ["evaluate", "log"] and population.iteration == 1


def test_a_checkpoint_write_torch_reports_as_failed_is_a_write_error_too(tmp_path: Path) -> None:
    from sb3_lemur.run_store import RunStore
    from sb3_lemur.write_errors import CheckpointWriteError, is_write_error, write_error_line

    def torch_failure(folder: Path) -> dict:
        (folder / "policy.pth").write_bytes(b"1" * 300)
        raise RuntimeError("PytorchStreamWriter failed writing file data/0: file write failed")

    with pytest.raises(CheckpointWriteError) as raised:
        RunStore(tmp_path).write(torch_failure)
    assert is_write_error(raised.value) and not (tmp_path / "checkpoint.tmp").exists()
    line = write_error_line(raised.value, tmp_path)
    assert f"cannot write a checkpoint in {tmp_path}" in line and "about 300 bytes" in line and "no checkpoint yet" in line


def test_child_processes_get_each_signal_once_also_when_they_start_after_it() -> None:
    from sb3_lemur.stopping import ChildProcesses

    class Child:
        def __init__(self) -> None:
            self.got: list[int] = []

        def send_signal(self, signum: int) -> None:
            self.got.append(signum)

    children, early, late = ChildProcesses(), Child(), Child()
    children.add(early)  # type: ignore[arg-type]
    children.pass_on(signal.SIGTERM)
    children.add(late)  # type: ignore[arg-type]  # started after the signal: gets it on registering
    assert early.got == [signal.SIGTERM] and late.got == [signal.SIGTERM]
    children.pass_on(signal.SIGINT)  # the second signal
    assert early.got == late.got == [signal.SIGTERM, signal.SIGINT]
    children.reset()
    fresh = Child()
    children.add(fresh)  # type: ignore[arg-type]
    assert fresh.got == []  # a new invocation starts without the old signals
