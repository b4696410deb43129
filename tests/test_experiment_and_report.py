"""The experiment runner (validation, fixed run folders, skip / resume / restart) and the Markdown report."""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np
import pytest
import yaml
from matplotlib.image import imread

from sb3_lemur import experiment, report

ENV = "mo-two-goal-point-v0"
TINY = [
    "n_timesteps:500", "explorer_steps:300", "population.exchange_every:250", "population.pop_size:2",
    "queries_per_session:20", "total_queries:40", "checkpoint_freq:250",
]  # fmt: skip


def write_file(path: Path, values: dict) -> Path:
    path.write_text(yaml.safe_dump(values, sort_keys=False))
    return path


def tiny_file(tmp_path: Path, **top) -> Path:
    return write_file(
        tmp_path / "tiny.yml",
        {"seeds": [0, 1], **top, "runs": [{"algo": "lemur", "env": ENV, "params": TINY, "name": "tiny"}]},
    )


def results_path(log: Path, seed: int, name: str = "tiny", algo: str = "lemur") -> Path:
    return log / name / f"seed_{seed}" / algo / f"{ENV}_1" / "results.json"


# ---------------------------------------------------------------------- the runner, with real train processes
def test_runs_then_skips_then_resumes_the_killed_run(tmp_path):
    log = tmp_path / "logs"
    argv = [str(tiny_file(tmp_path)), "-f", str(log), "--max-procs", "2", "--threads-per-run", "1"]

    first = experiment.main(argv)
    assert [(o.spec.seed, o.status) for o in first] == [(0, "done"), (1, "done")]
    results = [results_path(log, seed) for seed in (0, 1)]
    assert [json.loads(path.read_text())["seed"] for path in results] == [0, 1]
    assert all(o.hypervolume is not None and o.hypervolume > 0 for o in first)
    mtimes = [path.stat().st_mtime_ns for path in results]

    second = experiment.main(argv)
    assert [o.status for o in second] == ["skipped", "skipped"]
    assert all(o.command == () for o in second), "a skipped run must not start a process"
    assert [path.stat().st_mtime_ns for path in results] == mtimes

    # A run killed after its last checkpoint: the checkpoint is there, results.json is not.
    results[1].unlink()
    assert (results[1].parent / "checkpoint" / "lemur.json").is_file()
    third = experiment.main(argv)
    assert [o.status for o in third] == ["skipped", "resumed"]
    assert third[1].command[third[1].command.index("--resume") + 1] == str(results[1].parent)
    assert results[1].is_file() and results[0].stat().st_mtime_ns == mtimes[0]
    assert not (log / "tiny" / "seed_1" / "lemur" / f"{ENV}_2").exists(), "a resume must not start a second run"
    assert (log / "tiny" / "seed_1" / experiment.STDOUT_LOG).read_text().count("=== ") == 2


# ---------------------------------------------------------------------- the runner, with train faked
def fake_train(returncode: int = 0, write_results: bool = True):
    """A stand-in for experiment.run_child that does what train would to the run folder, recording the commands."""
    commands = []

    def run(command, **kwargs):
        commands.append(command)
        if "--resume" in command:
            run_dir = Path(command[command.index("--resume") + 1])
        else:
            run_dir = Path(command[command.index("-f") + 1]) / command[command.index("--algo") + 1] / f"{ENV}_1"
            assert not run_dir.exists(), "a fresh run must start in an empty folder"
            run_dir.mkdir(parents=True)
        if write_results:
            (run_dir / "results.json").write_text(json.dumps({"hypervolume": 42.0}))
        kwargs["stdout"].write("fake train\n")
        return subprocess.CompletedProcess(command, returncode)

    return run, commands


def test_plan_and_actions_follow_the_folder_state(tmp_path, monkeypatch, capsys):
    file = tiny_file(tmp_path, seeds=[0, 1, 2])
    log = tmp_path / "logs"
    stale = results_path(log, 0).parent  # half-created: args.yml, no checkpoint
    stale.mkdir(parents=True)
    (stale / "args.yml").write_text("algo: lemur\n")
    killed = results_path(log, 1).parent  # checkpointed, no results
    (killed / "checkpoint").mkdir(parents=True)
    (killed / "checkpoint" / "lemur.json").write_text("{}")
    (killed / "args.yml").write_text("algo: lemur\n")
    finished = results_path(log, 2)
    finished.parent.mkdir(parents=True)
    finished.write_text(json.dumps({"hypervolume": 7.0}))

    specs = experiment.plan(experiment.load_experiment(file), log)
    assert [s.action for s in specs] == ["start", "resume", "skip"]
    experiment.main([str(file), "-f", str(log), "--dry-run"])
    assert "--resume" in capsys.readouterr().out
    assert (stale / "args.yml").exists(), "a dry run must not touch the disk"

    run, commands = fake_train()
    monkeypatch.setattr(experiment, "run_child", run)
    outcomes = experiment.main([str(file), "-f", str(log)])
    assert [(o.status, o.hypervolume) for o in outcomes] == [("done", 42.0), ("resumed", 42.0), ("skipped", 7.0)]
    assert not (stale / "args.yml").exists(), "the stale folder is removed before the fresh start"
    assert len(commands) == 2 and "--resume" not in commands[0] and "--resume" in commands[1]
    assert commands[0][-len(TINY) - 1 :] == ["-params", *TINY]
    assert "1 done, 1 skipped, 1 resumed, 0 failed" in capsys.readouterr().out


@pytest.mark.parametrize(("returncode", "write_results"), [(1, False), (0, False)])
def test_a_failed_run_makes_the_exit_status_non_zero(tmp_path, monkeypatch, capsys, returncode, write_results):
    run, _ = fake_train(returncode, write_results)
    monkeypatch.setattr(experiment, "run_child", run)
    with pytest.raises(SystemExit) as exit_info:
        experiment.main([str(tiny_file(tmp_path)), "-f", str(tmp_path / "logs")])
    assert exit_info.value.code == 1
    out = capsys.readouterr().out
    assert "0 done, 0 skipped, 0 resumed, 2 failed" in out and "stdout.log" in out
    assert ("exit status 1: fake train" if returncode else "without writing") in out


def test_each_run_announcement_is_one_write_of_a_whole_line(tmp_path, monkeypatch):
    """Runs start in pool threads at once: a line written in two pieces (text, then newline) can interleave."""
    writes: list[str] = []

    class Recorder:
        def write(self, text: str) -> int:
            writes.append(text)
            return len(text)

        def flush(self) -> None:
            pass

    run, _ = fake_train()
    monkeypatch.setattr(experiment, "run_child", run)
    monkeypatch.setattr("sys.stdout", Recorder())
    experiment.main([str(tiny_file(tmp_path)), "-f", str(tmp_path / "logs"), "--max-procs", "2"])
    announcements = [text for text in writes if "starting" in text]
    assert len(announcements) == 2 and all(text.endswith("\n") and text.count("\n") == 1 for text in announcements)


# ---------------------------------------------------------------------- validation
def run_entry(**values) -> dict:
    return {"algo": "lemur", "env": ENV, **values}


@pytest.mark.parametrize(
    ("values", "message"),
    [
        ({"runs": [run_entry()], "seed": [0]}, "unknown key 'seed'"),
        ({"runs": [run_entry(parms=["n_timesteps:10"])]}, "runs[0]: unknown key 'parms'"),
        ({"runs": [run_entry(algo="ppo")]}, "unknown algo 'ppo': use one of lemur, oracle"),
        ({"runs": [run_entry(), {"algo": "oracle"}]}, "runs[1]: missing 'env'"),
        ({"runs": [run_entry(env="CartPole-v1")]}, "no block for env 'CartPole-v1'"),
        ({"runs": [run_entry(params=["population.nope:3"])]}, "unknown key 'nope'"),
        ({"runs": [run_entry(params=["n_timesteps=3"])]}, "not a 'key:value' string"),
        ({"runs": [run_entry(), run_entry(algo="oracle", name="lemur_x"), run_entry(name="lemur_x")]}, "own name"),
        ({"runs": [run_entry(), run_entry()]}, "own name"),
        ({"runs": []}, "'runs' must be a non-empty list"),
        ({"runs": [run_entry()], "seeds": [0, "1"]}, "list of integers"),
        ({"runs": [run_entry()], "threads_per_run": 0}, "positive integer"),
        ({"runs": [run_entry(name="a/b")]}, "folder name"),
    ],
)
def test_validation_errors_name_the_key(tmp_path, capsys, values, message):
    file = write_file(tmp_path / "bad.yml", values)
    with pytest.raises(experiment.ExperimentError) as error:
        experiment.load_experiment(file)
    assert message in str(error.value)
    with pytest.raises(SystemExit) as exit_info:
        experiment.main([str(file), "--dry-run"])
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and message in err and err.count("\n") == 1


def test_default_names_are_stable_and_params_may_be_a_mapping(tmp_path):
    listed = write_file(tmp_path / "a.yml", {"runs": [run_entry(params=["n_timesteps:500", "population.pop_size:2"])]})
    mapped = write_file(tmp_path / "b.yml", {"runs": [run_entry(params={"n_timesteps": 500, "population.pop_size": 2})]})
    other = write_file(tmp_path / "c.yml", {"runs": [run_entry(params=["n_timesteps:600"])]})
    names = [experiment.load_experiment(file).runs[0].name for file in (listed, mapped, other)]
    assert names[0] == names[1] == experiment.default_name("lemur", ENV, ("n_timesteps:500", "population.pop_size:2"))
    assert names[0].startswith("lemur_") and names[2] != names[0]
    loaded = experiment.load_experiment(listed)
    assert loaded.runs[0].seeds == (0,) and loaded.default_log_dir() == Path("logs") / "a"


def test_the_shipped_experiment_file_is_valid():
    shipped = experiment.load_experiment(Path(__file__).resolve().parent.parent / "experiments" / "small_lemur_vs_oracle.yml")
    assert {run.algo for run in shipped.runs} == {"lemur", "oracle"}
    assert all(run.env == ENV and run.seeds == (0, 1) for run in shipped.runs)


# ---------------------------------------------------------------------- the report
def write_run(run_dir: Path, algo: str, seed: int, hypervolume, sparsity, alignment, queries, wall_time_s, eum=None) -> None:
    run_dir.mkdir(parents=True)
    results = {
        "eum": eum,
        "env": ENV, "algo": algo, "seed": seed, "env_steps": 500, "queries_per_teacher": queries,
        "wall_time_s": wall_time_s, "teacher_names": ["A", "B"], "front": [[-10.0, -50.0], [-40.0, -12.0]],
        "hypervolume": hypervolume, "sparsity": sparsity, "reward_alignment": alignment,
    }  # fmt: skip
    (run_dir / "results.json").write_text(json.dumps(results))
    rows = ["population/env_steps,validation/gt_teacher_A_return,validation/gt_teacher_B_return,validation/hypervolume"]
    rows += [f"{step},{-100 + step / 10 + seed},{-90 + step / 20},{hypervolume * step / 500}" for step in (250, 500)]
    (run_dir / "progress.csv").write_text("\n".join(rows) + "\n")


def alignment(spearman: float) -> dict:
    return {"spearman": spearman, "pearson": 0.9, "voc_traj": 0.8, "kendall_tau": 0.5, "tac": 1.0}


def row(markdown: str, section: str, method: str) -> list[str]:
    """The cells after (env, method, n) of a method's row in a section's table."""
    table = markdown.split(f"## {section}")[1].split("##")[0]
    for line in table.splitlines():
        cells = [cell.strip() for cell in line.strip("|").split("|")]
        if cells[:2] == [ENV, method]:
            return cells[2:]
    raise AssertionError(f"no row for {method} in {section}")


def test_report_tables_hold_mean_and_sample_std_over_seeds(tmp_path, capsys):
    log = tmp_path / "logs"
    write_run(log / "lemur" / f"{ENV}_1", "lemur", 0, 100.0, 2.0, alignment(0.5), {"A": 10, "B": 20}, 10.0, -20.0)
    write_run(log / "lemur" / f"{ENV}_2", "lemur", 1, 120.0, 4.0, alignment(0.7), {"A": 10, "B": 30}, 14.0, -22.0)
    write_run(log / "oracle" / f"{ENV}_1", "oracle", 0, 200.0, 5.0, None, {}, 8.0, -30.0)
    write_run(log / "oracle" / f"{ENV}_2", "oracle", 1, 210.0, None, None, {}, 8.0)
    (log / "lemur" / f"{ENV}_3").mkdir()  # an unfinished run: no results.json, left out

    markdown = report.main([str(log)])
    assert capsys.readouterr().out == markdown == (log / "report.md").read_text()
    # hypervolume: mean 110, sample std sqrt((10^2 + 10^2) / 1) = 14.14; sparsity 3 ± 1.414; oracle: 205 ± 7.07
    # EUM: -20 and -22 (lemur), -30 and absent (oracle); HV / Oracle: 110 / 205 = 0.54
    assert row(markdown, "Front quality", "lemur") == ["2", "110.0 ± 14.1", "3.000 ± 1.414", "-21.00 ± 1.41", "0.54"]
    assert row(markdown, "Front quality", "oracle") == ["2", "205.0 ± 7.1", "5.000 (n=1)", "-30.00 (n=1)", "-"]
    assert row(markdown, "Reward models", "lemur") == [
        "2", "0.6000 ± 0.1414", "0.9000 ± 0.0000", "0.8000 ± 0.0000", "0.5000 ± 0.0000", "1.000 ± 0.000",
    ]  # fmt: skip
    assert row(markdown, "Reward models", "oracle") == ["2", "-", "-", "-", "-", "-"]
    assert row(markdown, "Budget", "lemur") == ["2", "500 ± 0", "A: 10 ± 0, B: 25.0 ± 7.1", "12.00 ± 2.83"]
    assert row(markdown, "Budget", "oracle") == ["2", "500 ± 0", "-", "8.000 ± 0.000"]
    for figure in (f"learning_curves_{ENV}.png", f"pareto_front_{ENV}.png"):
        assert (log / "plots" / figure).is_file() and f"](plots/{figure})" in markdown
    # No run logged its reward alignment over training: no alignment figure.
    assert not (log / "plots" / f"reward_alignment_{ENV}.png").exists()


def test_report_adds_the_archive_evaluation_where_runs_have_one(tmp_path):
    log = tmp_path / "logs"
    write_run(log / "lemur" / f"{ENV}_1", "lemur", 0, 100.0, 2.0, alignment(0.5), {"A": 10}, 10.0, -20.0)
    write_run(log / "lemur" / f"{ENV}_2", "lemur", 1, 120.0, 4.0, alignment(0.7), {"A": 10}, 14.0, -22.0)
    write_run(log / "oracle" / f"{ENV}_1", "oracle", 0, 200.0, 5.0, None, {}, 8.0, -30.0)
    markdown = report.main([str(log), "--no-plots"])
    assert "archive HV" not in markdown  # no run was re-evaluated with --archive: the table is as before

    archive = {"front": [[1.0, 2.0]], "steps": [250], "members": [0], "hypervolume": 300.0, "eum": 5.0}
    (log / "lemur" / f"{ENV}_1" / "evaluation.json").write_text(json.dumps({"archive": archive}))
    (log / "oracle" / f"{ENV}_1" / "evaluation.json").write_text(json.dumps({"archive": {**archive, "hypervolume": 400.0}}))
    (log / "lemur" / f"{ENV}_2" / "evaluation.json").write_text("{not json")  # damaged: that run has no archive cell
    with pytest.warns(UserWarning, match="unreadable"):
        markdown = report.main([str(log), "--no-plots"])
    # hypervolume, sparsity, EUM, HV / Oracle, then archive HV, archive EUM, archive HV / Oracle (300 / 400)
    assert row(markdown, "Front quality", "lemur")[5:] == ["300.0 (n=1)", "5.000 (n=1)", "0.75"]
    assert row(markdown, "Front quality", "oracle")[5:] == ["400.0", "5.000", "-"]


def test_report_draws_reward_alignment_over_training_when_runs_logged_it(tmp_path):
    log = tmp_path / "logs"
    write_run(log / "lemur" / f"{ENV}_1", "lemur", 0, 100.0, 2.0, alignment(0.5), {"A": 10}, 10.0)
    write_run(log / "oracle" / f"{ENV}_1", "oracle", 0, 200.0, 5.0, None, {}, 8.0)
    progress = log / "lemur" / f"{ENV}_1" / "progress.csv"
    lines = progress.read_text().splitlines()
    lines = [lines[0] + ",alignment/spearman"] + [line + f",{0.2 * i}" for i, line in enumerate(lines[1:], 1)]
    progress.write_text("\n".join(lines) + "\n")

    markdown = report.main([str(log)])
    figure = log / "plots" / f"reward_alignment_{ENV}.png"
    assert figure.is_file() and f"](plots/{figure.name})" in markdown
    assert np.ptp(imread(figure)[..., :3]) > 0.5


def test_report_names_methods_after_experiment_entries(tmp_path):
    log = tmp_path / "logs"
    write_run(log / "lemur_small" / "seed_0" / "lemur" / f"{ENV}_1", "lemur", 0, 1.0, 1.0, alignment(0.1), {}, 1.0)
    write_run(log / "lemur_small" / "seed_1" / "lemur" / f"{ENV}_1", "lemur", 1, 3.0, 1.0, alignment(0.1), {}, 1.0)
    write_run(log / "oracle" / "seed_0" / "oracle" / f"{ENV}_1", "oracle", 0, 5.0, 1.0, None, {}, 1.0)
    runs = report.find_runs(log)
    assert sorted({run.algo for run in runs}) == ["lemur_small (lemur)", "oracle"]
    markdown = report.main([str(log), "-o", str(tmp_path / "out" / "r.md"), "--no-plots"])
    assert row(markdown, "Front quality", "lemur_small (lemur)")[:2] == ["2", "2.000 ± 1.414"]
    assert (tmp_path / "out" / "r.md").is_file() and "![" not in markdown


def test_report_names_methods_of_the_evidence_layout(tmp_path):
    # docs/evidence/<env>/runs/<method>_s<seed>/: two methods of one algo stay apart.
    runs_dir = tmp_path / "runs"
    write_run(runs_dir / "lemur_s0", "lemur", 0, 1.0, 1.0, alignment(0.1), {}, 1.0)
    write_run(runs_dir / "lemur_ensemble_s0", "lemur", 0, 3.0, 1.0, alignment(0.1), {}, 1.0)
    write_run(runs_dir / "lemur_ensemble_s1", "lemur", 1, 5.0, 1.0, alignment(0.1), {}, 1.0)
    write_run(runs_dir / "oracle_s0", "oracle", 0, 5.0, 1.0, None, {}, 1.0)
    assert sorted({run.algo for run in report.find_runs(runs_dir)}) == ["lemur", "lemur_ensemble (lemur)", "oracle"]
    markdown = report.main([str(runs_dir), "--no-plots"])
    assert row(markdown, "Front quality", "lemur_ensemble (lemur)")[:2] == ["2", "4.000 ± 1.414"]


def test_report_without_results_is_a_one_line_error(tmp_path, capsys):
    with pytest.raises(SystemExit) as exit_info:
        report.main([str(tmp_path)])
    assert exit_info.value.code == 2 and "no readable results.json" in capsys.readouterr().err


def test_fairness_columns_use_the_fairest_member() -> None:
    from sb3_lemur.report import fairest_member

    # GGF weights (2/3, 1/3) on the sorted returns: (-10, -50) -> -36.7, (-30, -30) -> -30, the fairer one.
    figures = fairest_member({"front": [[-10.0, -50.0], [-30.0, -30.0]]})
    assert figures == {"welfare": -30.0, "coefficient_of_variation": 0.0, "min_objective": -30.0}
    assert fairest_member({"front": None}) is None
