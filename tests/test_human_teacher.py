"""Human teachers in a LEMUR run: config entries, the CLI's URL, training that never waits, and a resumed run that
serves the unanswered queries again and keeps the answered ones."""

from __future__ import annotations

import os

import numpy as np
import pytest

from sb3_lemur.config import ConfigError, load_zoo_config
from sb3_lemur.human.teacher import HumanTeacher
from sb3_lemur.lemur import LEMUR
from sb3_lemur.train import main

ENV = "mo-two-goal-point-v0"
TINY = [
    "explorer_steps:200", "explorer.learning_starts:100", "queries_per_session:4", "total_queries:8",
    "feedback_interval:200", "population.exchange_every:200", "population.pop_size:2", "checkpoint_freq:0",
    "reward_model.epochs_first:3", "reward_model.epochs_update:2", "member.batch_size:32", "eval_episodes:1",
]  # fmt: skip


def test_config_accepts_human_teachers_and_rejects_bad_entries():
    config = load_zoo_config("lemur", ENV, overrides=["teachers:human"])
    assert [(t.name, t.kind, t.weights) for t in config.teachers] == [("human", "human", None)]
    assert config.human.host == "127.0.0.1" and config.human.port == 0
    mixed = load_zoo_config("lemur", ENV, overrides=["teachers:[{name: ann, kind: human}, {name: B, weights: [0.2, 0.8]}]"])
    assert [t.kind for t in mixed.teachers] == ["human", "scripted"]
    with pytest.raises(ConfigError, match="kind 'robot'"):
        load_zoo_config("lemur", ENV, overrides=["teachers:[{name: r, kind: robot}]"])
    with pytest.raises(ConfigError, match="scripted teacher 'B' needs weights"):
        load_zoo_config("lemur", ENV, overrides=["teachers:[{name: B}]"])
    with pytest.raises(ConfigError, match="refit_labels"):
        load_zoo_config("lemur", ENV, overrides=["teachers:human", "human.refit_labels:0"])
    with pytest.raises(ConfigError, match="frame_size"):
        load_zoo_config("lemur", ENV, overrides=["teachers:human", "human.frame_size:100"])
    with pytest.raises(ConfigError, match="frame_stride"):
        load_zoo_config("lemur", ENV, overrides=["teachers:human", "human.frame_stride:0"])
    with pytest.raises(ConfigError, match="shadows"):
        load_zoo_config("lemur", ENV, overrides=["teachers:human", "human.shadows:maybe"])
    drawn = load_zoo_config("lemur", ENV, overrides=["teachers:human", "human.frame_stride:2", "human.shadows:true"])
    assert (drawn.human.frame_stride, drawn.human.shadows, drawn.human.reflections) == (2, True, False)


def test_human_teachers_need_the_lemur_algo(tmp_path):
    config = load_zoo_config("lemur", ENV, overrides=["teachers:human", *TINY])
    with pytest.raises(ConfigError, match="human teachers \\(human\\) need --algo lemur"):
        LEMUR(ENV, config, tmp_path, algo="oracle", verbose=0)


def test_cli_prints_the_url_never_waits_and_a_resumed_run_keeps_the_answers(tmp_path, capsys):
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    results = main(["--algo", "lemur", "--env", ENV, "-f", str(tmp_path), "-n", "400", "--no-plots", "--verbose", "0",
                    "-params", "teachers:human", *TINY])  # fmt: skip
    out = capsys.readouterr().out
    url = next(line for line in out.splitlines() if line.startswith("labelling page for teacher human: "))
    assert url.split(": ", 1)[1].startswith("http://127.0.0.1:") and "?token=" in url
    # Nobody answered: training ran its 400 steps, the human's queries wait (8 = the budget), no label was invented.
    assert results["env_steps"] == 400 and results["queries_per_teacher"] == {"human": 0}
    # A person's utility is unknown: both fronts are learned returns, and say so; no hypervolume in unknown units.
    assert results["front_returns"] == results["final_members"]["front_returns"] == "learned"
    assert results["front"] and results["final_members"]["front"] and results["hypervolume"] is None
    run_dir = tmp_path / "lemur" / f"{ENV}_1"
    from sb3_lemur.plot import main as plot_main

    plot_main([str(tmp_path), "-o", str(tmp_path / "plots")])
    assert (tmp_path / "plots" / f"pareto_front_{ENV}.png").stat().st_size > 0
    capsys.readouterr()

    lemur = LEMUR.load(run_dir, verbose=0)
    human = lemur.teacher("human")
    assert isinstance(human, HumanTeacher) and human.budget == 8
    np.testing.assert_allclose(human.anchor, [0.5, 0.5])
    waiting = [q.query_id for q in human.unanswered()]
    assert waiting == list(range(8))
    human.answer(human.next_query().query_id, 1)
    human.answer(human.next_query().query_id, "skip")
    human.answer(human.next_query().query_id, 0.5)
    lemur.close()

    resumed = LEMUR.load(run_dir, verbose=0)
    assert resumed.start_labelling(quiet=True)["human"] == url.split(": ", 1)[1]  # the page's URL survives the resume
    human = resumed.teacher("human")
    assert [q.query_id for q in human.unanswered()] == [3, 4, 5, 6, 7]  # re-served; the answered ones kept
    assert resumed.queries_used() == {"human": 2}
    assert resumed.learner.datasets["human"].labels.tolist() == [1.0, 0.5]
    # The budget counts labels and waiting queries (2 + 5 of 8; a skip is no label): the next session asks one more.
    resumed._feedback(["human"], resumed.num_timesteps)
    assert human.outstanding() == 6 and resumed.queries_used() == {"human": 2}
    resumed.close()


def test_more_teachers_than_members_is_refused_before_any_work(tmp_path, capsys):
    teachers = "teachers:[{name: A, weights: [1.0, 0.0]}, {name: B, weights: [0.0, 1.0]}, {name: C, kind: human}]"
    with pytest.raises(SystemExit) as error:
        main(["--algo", "lemur", "--env", ENV, "-f", str(tmp_path), "-n", "400", "--no-plots", "--verbose", "0",
              "-params", teachers, "ref_point:[-200.0, -200.0, -200.0]", *TINY])  # fmt: skip
    assert error.value.code == 2
    message = capsys.readouterr().err.strip()
    assert len(message.splitlines()) == 1 and "population.pop_size:3" in message
    assert not any(tmp_path.rglob("config.yml"))  # stopped before the run folder was written
