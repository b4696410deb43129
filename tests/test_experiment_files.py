"""The shipped experiment files: each parses and validates as the runner would, and says what it claims. No training."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from sb3_lemur import experiment
from sb3_lemur.config import configured_envs, load_zoo_config
from sb3_lemur.preferences.schedule import feedback_schedule, labels_spent

EXPERIMENTS = Path(__file__).resolve().parent.parent / "experiments"
ZOO = EXPERIMENTS.parent / "zoo_configs"
FILES = sorted(EXPERIMENTS.glob("*.yml"))
ABLATIONS = sorted(EXPERIMENTS.glob("ablation_*.yml"))
SMALL = EXPERIMENTS / "ablations_small.yml"
CHEETAH = "mo-halfcheetah-v5"
FAMILIES = (
    "components", "label_noise", "query_budget", "query_length", "query_sampling", "reward_model", "conflict",
    "overlapping", "more_teachers", "teacher_added", "nonstationary",
)  # fmt: skip


def configs(path: Path) -> dict[str, tuple[experiment.RunEntry, object]]:
    """Each run's entry and its validated zoo config with the run's params, by run name."""
    parsed = experiment.load_experiment(path)
    return {run.name: (run, load_zoo_config(run.algo, run.env, run.conf_file, list(run.params))) for run in parsed.runs}


def test_the_files_are_there():
    assert {p.stem for p in ABLATIONS} == {f"ablation_{family}" for family in FAMILIES}
    assert SMALL.is_file()


@pytest.mark.parametrize("path", FILES, ids=lambda p: p.name)
def test_every_file_validates_and_names_every_run(path):
    parsed = experiment.load_experiment(path)  # the runner's own validation, zoo config and overrides included
    assert parsed.runs
    raw = yaml.safe_load(path.read_text())
    assert all("name" in run for run in raw["runs"]), "give every run an explicit name"
    for run in parsed.runs:  # and again by hand, as train would
        load_zoo_config(run.algo, run.env, run.conf_file, list(run.params))


@pytest.mark.parametrize("path", ABLATIONS, ids=lambda p: p.name)
def test_ablations_run_at_the_paper_budget_with_5_seeds(path):
    parsed = experiment.load_experiment(path)
    assert parsed.default_log_dir() == Path("logs") / path.stem
    zoo = load_zoo_config("lemur", CHEETAH)
    for run, config in configs(path).values():
        assert run.env == CHEETAH and run.seeds == (0, 1, 2, 3, 4)
        assert (config.n_timesteps, config.explorer_steps or zoo.explorer_steps) == (zoo.n_timesteps, zoo.explorer_steps)
        assert config.member.batch_size == zoo.member.batch_size
        assert config.ref_point is not None and len(config.ref_point) == len(config.teachers)
    text = path.read_text()
    assert "ablations_small.yml" in text and "n_timesteps:20000" in text  # the documented small-budget override


def weights(config) -> list[list[float]]:
    return [t.weights for t in config.teachers]


def test_the_ablations_vary_what_they_claim():
    c = configs(EXPERIMENTS / "ablation_components.yml")
    assert c["no_shared_buffer"][1].population.shared_buffer is False
    assert c["no_relabel"][1].population.relabel is False
    assert c["no_pretraining"][1].explorer_steps == 0
    assert c["lemur"][1] == load_zoo_config("lemur", CHEETAH)

    c = configs(EXPERIMENTS / "ablation_label_noise.yml")
    assert sorted({t.eps for _, cfg in c.values() for t in cfg.teachers}) == [0.0, 0.05, 0.10, 0.15]
    assert all(len({t.eps for t in cfg.teachers}) == 1 and weights(cfg) == [[0.6, 0.4], [0.4, 0.6]] for _, cfg in c.values())

    c = configs(EXPERIMENTS / "ablation_query_budget.yml")
    assert sorted(cfg.total_queries for _, cfg in c.values()) == [260, 1300, 2600, 3900, 5200]
    assert all(cfg.queries_per_session * 13 == cfg.total_queries for _, cfg in c.values())

    c = configs(EXPERIMENTS / "ablation_query_length.yml")
    assert sorted(cfg.segment_length for _, cfg in c.values()) == [1, 35, 50]
    c = configs(EXPERIMENTS / "ablation_query_sampling.yml")
    assert sorted(cfg.query_sampler for _, cfg in c.values()) == ["entropy", "uniform"]
    c = configs(EXPERIMENTS / "ablation_reward_model.yml")
    assert sorted(cfg.reward_model.kind for _, cfg in c.values()) == ["ensemble", "weight_conditioned"]

    c = configs(EXPERIMENTS / "ablation_conflict.yml")
    levels = {"medium": [[0.6, 0.4], [0.4, 0.6]], "hard": [[0.75, 0.25], [0.25, 0.75]], "harder": [[0.9, 0.1], [0.1, 0.9]]}
    for level, expected in levels.items():
        for algo in ("lemur", "oracle"):
            run, cfg = c[f"{level}_{algo}"]
            assert run.algo == algo and weights(cfg) == expected
    c = configs(EXPERIMENTS / "ablation_overlapping.yml")
    assert {run.algo for run, _ in c.values()} == {"lemur", "oracle"}
    assert all(weights(cfg) == [[0.55, 0.45], [0.45, 0.55]] for _, cfg in c.values())

    c = configs(EXPERIMENTS / "ablation_more_teachers.yml")
    assert weights(c["teachers_3"][1]) == [[0.6, 0.4], [0.4, 0.6], [0.5, 0.5]]
    assert weights(c["teachers_4"][1]) == [[0.6, 0.4], [0.4, 0.6], [0.5, 0.5], [0.8, 0.2]]
    assert c["teachers_4"][1].ref_point == [-300.0] * 4

    ((_, cfg),) = configs(EXPERIMENTS / "ablation_teacher_added.yml").values()
    assert [t.start_step for t in cfg.teachers] == [0, 0, 400_000] and cfg.teachers[2].weights == [0.5, 0.5]
    assert cfg.ref_point == [-300.0] * 3

    ((_, cfg),) = configs(EXPERIMENTS / "ablation_nonstationary.yml").values()
    assert cfg.teachers[0].schedule == [[200_000, [0.3, 0.7]]] and cfg.teachers[1].schedule == []


def test_the_small_file_runs_every_ablation_at_a_small_budget():
    small = configs(SMALL)
    expected = {f"{path.stem.removeprefix('ablation_')}.{run.name}" for path in ABLATIONS
                for run in experiment.load_experiment(path).runs}  # fmt: skip
    # the same runs, except that the query budgets are scaled to the small budget (and named by their value)
    budgets = {name for name in small if name.startswith("query_budget.")}
    assert set(small) - budgets == {name for name in expected if not name.startswith("query_budget.")}
    assert sorted(small[name][1].total_queries for name in budgets) == [60, 300, 600, 900, 1200]
    for name, (run, cfg) in small.items():
        assert run.seeds == (0,) and run.env == CHEETAH
        assert cfg.n_timesteps == 20_000 and cfg.population.exchange_every == 2500 and cfg.feedback_interval == 5000
        assert cfg.member.batch_size == 256 and cfg.total_queries <= 1200
        assert cfg.explorer_steps == (0 if name == "components.no_pretraining" else 5000)
        assert all(t.start_step < cfg.n_timesteps for t in cfg.teachers)
        assert all(step < cfg.n_timesteps for t in cfg.teachers for step, _ in t.schedule)


def test_dry_run_prints_every_run_and_touches_nothing(tmp_path, capsys):
    path = EXPERIMENTS / "ablation_conflict.yml"
    log = tmp_path / "logs"
    assert experiment.main([str(path), "-f", str(log), "--dry-run"]) == []
    out = capsys.readouterr().out
    for level in ("medium", "hard", "harder"):
        for algo in ("lemur", "oracle"):
            assert f"{level}_{algo}" in out
    assert out.count(" start ") == 6 * 5 and "--algo oracle" in out and "-params teachers:[" in out
    assert not log.exists()


# ---------------------------------------------------------------------- the query schedule (paper: 13 sessions of M)


@pytest.mark.parametrize("env", [e for e in configured_envs("lemur") if not e.startswith("mo-two-goal-point")])
def test_a_default_run_spends_13_sessions_of_m_per_teacher(env):
    config = load_zoo_config("lemur", env)
    sessions = feedback_schedule(config)
    assert [s.queries for s in sessions] == [config.queries_per_session] * 13
    assert labels_spent(config) == config.total_queries == 13 * config.queries_per_session
    assert sessions[0].step == 0 and sessions[-1].step < config.n_timesteps
    if env == CHEETAH:
        assert config.total_queries == 3900 and config.feedback_interval == 60_000  # Figure 3's default


@pytest.mark.parametrize("path", [EXPERIMENTS / "ablation_query_budget.yml", SMALL], ids=lambda p: p.name)
def test_every_budget_arm_spends_exactly_its_budget_over_online_sessions(path):
    arms = {name: cfg for name, (_, cfg) in configs(path).items() if "queries_" in name}
    assert len(arms) == 5
    for name, cfg in arms.items():
        budget = int(name.rsplit("queries_", 1)[1])
        sessions = feedback_schedule(cfg)
        assert labels_spent(cfg) == cfg.total_queries == budget, name
        assert len(sessions) > 1 and len({s.queries for s in sessions}) == 1, name  # spread evenly, not all at once


def test_the_schedule_matches_lemurs_loop_without_pretraining():
    config = load_zoo_config("lemur", CHEETAH, overrides=["explorer_steps:0"])
    sessions = feedback_schedule(config)
    assert sessions[0].step == config.population.exchange_every and len(sessions) == 13


def test_cheetah_asks_by_disagreement_over_the_mixture_and_the_paper_file_uniformly():
    # The shipped default departs from the paper's uniform queries (docs/deviations.md); the paper file restores them.
    shipped = load_zoo_config("lemur", CHEETAH)
    assert (shipped.query_sampler, shipped.query_source, shipped.query_recent_share) == ("disagreement", "mixture", 0.5)
    paper = load_zoo_config("lemur", CHEETAH, ZOO / "paper" / "lemur.yml")
    assert (paper.query_sampler, paper.query_source) == ("uniform", "uniform")
    for env in configured_envs("lemur"):  # no other env has been measured with them
        if env != CHEETAH:
            config = load_zoo_config("lemur", env)
            assert (config.query_sampler, config.query_source) == ("uniform", "uniform"), env
    # The evidence file runs the shipped queries: it sets only the budget and the schedule.
    c = configs(EXPERIMENTS / "evidence_cheetah_queries.yml")
    assert c["lemur"][1].query_sampler == "disagreement" and c["lemur"][1].feedback_steps == [0, 10000, 25000, 40000, 50000]
    assert c["lemur_ensemble"][1].reward_model.kind == "ensemble" and labels_spent(c["lemur"][1]) == 1200


def test_the_shipped_cheetah_evidence_differs_from_the_query_evidence_only_in_its_engine():
    queries = configs(EXPERIMENTS / "evidence_cheetah_queries.yml")["lemur"][1]
    shipped = configs(EXPERIMENTS / "evidence_cheetah_shipped.yml")["lemur"][1]
    assert differing(queries, shipped) == {"population.engine", "population.warmup_engine"}
    assert (shipped.population.engine, shipped.population.warmup_turns) == ("batched", 6)
    assert shipped.population.warmup_engine == "batched"  # the solo turns in the six env copies: behind with LEMUR
    # The zoo block's engine: batched after the sequential engine's own first iteration.
    zoo = load_zoo_config("lemur", CHEETAH).population
    assert (zoo.engine, zoo.warmup_turns, zoo.warmup_engine) == ("batched", 6, "sequential")
    assert load_zoo_config("lemur", CHEETAH, ZOO / "paper" / "lemur.yml").population.engine == "sequential"


def test_the_extra_engine_seeds_repeat_the_two_cheetah_evidence_files():
    extra = configs(EXPERIMENTS / "engine_lemur_cheetah.yml")
    queries = configs(EXPERIMENTS / "evidence_cheetah_queries.yml")["lemur"][1]
    shipped = configs(EXPERIMENTS / "evidence_cheetah_shipped.yml")["lemur"][1]
    assert flatten(extra["lemur_sequential"][1].to_dict()) == flatten(queries.to_dict())
    assert flatten(extra["lemur_batched_warmup"][1].to_dict()) == flatten(shipped.to_dict())


def test_the_cadence_lever_differs_from_the_3_member_evidence_in_its_schedule_only():
    evidence = configs(EXPERIMENTS / "evidence_cheetah_members3.yml")["lemur"][1]
    cadence = configs(EXPERIMENTS / "cheetah_members3_cadence.yml")["lemur_every_turn"][1]
    assert differing(evidence, cadence) == {"feedback_steps", "feedback_interval", "queries_per_session"}
    sessions = feedback_schedule(cadence)
    assert [s.step for s in sessions] == list(range(0, 60_000, 5000))  # one session after every turn
    assert labels_spent(cadence) == labels_spent(evidence) == 1200


def test_the_cadence_baselines_share_the_lever_s_schedule_and_queries():
    lever = configs(EXPERIMENTS / "cheetah_members3_cadence.yml")["lemur_every_turn"][1]
    baselines = configs(EXPERIMENTS / "cheetah_cadence_baselines.yml")
    assert differing(lever, baselines["lemur_ensemble_every_turn"][1]) == {"reward_model.kind"}
    utilitarian = baselines["utilitarian_every_turn"][1]
    assert feedback_schedule(utilitarian) == feedback_schedule(lever)
    for key in ("query_sampler", "query_source", "query_recent_steps", "query_recent_share", "segment_length"):
        assert getattr(utilitarian, key) == getattr(lever, key), key


def test_the_budget_runs_scale_the_3_member_evidence_s_steps_and_schedule_only():
    evidence = configs(EXPERIMENTS / "evidence_cheetah_members3.yml")["oracle"][1]
    budget = configs(EXPERIMENTS / "cheetah_budget.yml")
    oracle = budget["oracle_150k"][1]
    assert differing(evidence, oracle) == {"n_timesteps", "feedback_steps"}
    assert oracle.n_timesteps == 2.5 * evidence.n_timesteps
    steps = [s.step for s in feedback_schedule(oracle)]
    assert steps == [0, 25_000, 65_000, 100_000, 125_000]  # 0, 10k, 25k, 40k, 50k scaled by 2.5, on turn boundaries
    assert all(step % oracle.population.exchange_every == 0 for step in steps)
    assert differing(oracle, budget["lemur_150k"][1]) == set()  # the algo is the only difference
    utilitarian = budget["utilitarian_150k"][1]
    assert feedback_schedule(utilitarian) == feedback_schedule(oracle)
    assert labels_spent(utilitarian) == labels_spent(evidence) == 1200


def test_the_conflict_runs_change_only_the_teachers_and_their_reference_point():
    evidence = configs(EXPERIMENTS / "evidence_cheetah_members3.yml")["oracle"][1]
    conflict = configs(EXPERIMENTS / "cheetah_conflict.yml")
    oracle = conflict["oracle_harder"][1]
    assert differing(evidence, oracle) == {"teachers", "ref_point"}
    assert [list(t.weights) for t in oracle.teachers] == [[0.9, 0.1], [0.1, 0.9]]  # the paper's "harder" level
    assert differing(oracle, conflict["lemur_harder"][1]) == set()
    utilitarian = conflict["utilitarian_harder"][1]
    assert feedback_schedule(utilitarian) == feedback_schedule(oracle)
    assert labels_spent(utilitarian) == 1200
    assert list(utilitarian.ref_point) == list(oracle.ref_point) == [-430.0, -1860.0]


# ---------------------------------------------------------------------- each ablation varies one thing


def differing(a, b) -> set[str]:
    """The dotted keys whose values differ between two configs."""
    left, right = flatten(a.to_dict()), flatten(b.to_dict())
    return {key for key in left.keys() | right.keys() if left.get(key) != right.get(key)}


def flatten(value, prefix=""):
    if isinstance(value, dict):
        items = {}
        for key, inner in value.items():
            items.update(flatten(inner, f"{prefix}{key}."))
        return items
    return {prefix.rstrip("."): value}


# What each family's runs may change against the default config of their algo and env (one thing: a teacher panel
# comes with its reference point; a budget with its per-session share).
VARIED = {
    # Without a shared buffer only the sequential engine runs (the batched one needs it), so that run names it too.
    "components": [set(), {"population.shared_buffer", "population.engine"}, {"population.relabel"}, {"explorer_steps"}],
    "label_noise": [{"teachers"}],
    "query_budget": [{"total_queries", "queries_per_session"}, set()],
    "query_length": [{"segment_length"}, set()],
    "query_sampling": [{"query_sampler"}, set()],
    "reward_model": [{"reward_model.kind"}, set()],
    "conflict": [{"teachers"}, set()],
    "overlapping": [{"teachers"}],
    "more_teachers": [{"teachers", "ref_point"}],
    "teacher_added": [{"teachers", "ref_point"}],
    "nonstationary": [{"teachers"}],
}


@pytest.mark.parametrize("path", ABLATIONS, ids=lambda p: p.name)
def test_each_ablation_run_varies_one_thing_against_the_default(path):
    family = path.stem.removeprefix("ablation_")
    for name, (run, cfg) in configs(path).items():
        default = flatten(load_zoo_config(run.algo, run.env).to_dict())
        changed = {key for key, value in flatten(cfg.to_dict()).items() if default.get(key) != value}
        assert changed in VARIED[family], (name, changed)


# ---------------------------------------------------------------------- baselines under LEMUR's budget (Appendix F)


@pytest.mark.parametrize("env", configured_envs("lemur"))
def test_pbmorl_asks_as_many_queries_per_teacher_and_session_as_lemur(env):
    lemur = load_zoo_config("lemur", env)
    for algo in ("pbmorl_naive", "pbmorl_utilitarian"):
        config = load_zoo_config(algo, env)
        assert (config.queries_per_session, config.total_queries, config.feedback_interval) == (
            lemur.queries_per_session, lemur.total_queries, lemur.feedback_interval,
        )  # fmt: skip


@pytest.mark.parametrize("env", configured_envs("moral"))
def test_morals_active_queries_fit_its_morl_stage(env):
    config = load_zoo_config("moral", env)
    assert config.n_timesteps // config.moral.query_interval >= config.moral.active_queries


def test_morals_stage_2_sac_uses_appendix_f_settings():
    from gymnasium import spaces

    from sb3_lemur.baselines.moral import MORAL

    # What MORAL's runs give their SAC (LEMUR.member_kwargs asks the recipe).
    kwargs = MORAL.RECIPES["moral"].member_kwargs(load_zoo_config("moral", CHEETAH), spaces.Box(-1, 1, (6,)))
    assert kwargs["learning_rate"] == 3e-4 and kwargs["batch_size"] == 256  # the paper's MORAL stage-2 table
    assert "critic_learning_rate" not in kwargs and "target_entropy_scale" not in kwargs
    assert load_zoo_config("lemur", CHEETAH).member.critic_learning_rate == 1e-3  # LEMUR's members differ (own Q LR)


# ---------------------------------------------------------------------- evaluation protocol


@pytest.mark.parametrize("env", ["mo-halfcheetah-v5", "mo-hopper-v5", "mo-metaworld-drawer-close-v3"])
def test_mujoco_evaluates_5_episodes_per_member(env):
    assert load_zoo_config("lemur", env).eval_episodes == 5


def test_every_reference_point_says_why():
    lines = (Path(__file__).resolve().parent.parent / "zoo_configs" / "lemur.yml").read_text().splitlines()
    ref_lines = [line for line in lines if line.strip().startswith("ref_point:")]
    assert len(ref_lines) == len([e for e in configured_envs("lemur") if e != "mo-two-goal-point-discrete-v0"])
    assert all("#" in line and len(line.split("#", 1)[1].strip()) > 20 for line in ref_lines), ref_lines


def test_the_solo_engine_runs_differ_from_the_batched_warmup_runs_only_in_their_solo_turns():
    solo = configs(EXPERIMENTS / "engine_lemur_solo.yml")["lemur_batched_solo"][1]
    warmup = configs(EXPERIMENTS / "engine_lemur_cheetah.yml")["lemur_batched_warmup"][1]
    assert differing(warmup, solo) == {"population.warmup_turns"}
    # Every turn of the MORL stage is solo: 60k steps in turns of ceil(5000 / 6) * 6 = 5004.
    turn = -(-solo.population.exchange_every // solo.population.pop_size) * solo.population.pop_size
    assert solo.population.warmup_turns * turn >= solo.n_timesteps > (solo.population.warmup_turns - 1) * turn


def test_the_sequential_warmup_runs_differ_from_the_batched_warmup_runs_only_in_how_the_warmup_collects():
    runs = configs(EXPERIMENTS / "engine_seqwarmup_cheetah.yml")
    lemur, oracle = runs["lemur_batched_seqwarmup"][1], runs["batched_seqwarmup"][1]
    assert differing(configs(EXPERIMENTS / "engine_lemur_cheetah.yml")["lemur_batched_warmup"][1], lemur) == {
        "population.warmup_engine"
    }
    assert differing(configs(EXPERIMENTS / "engine_cheetah.yml")["batched_warmup"][1], oracle) == {"population.warmup_engine"}
    assert lemur.population.warmup_engine == oracle.population.warmup_engine == "sequential"
    # LEMUR on every seed the sequential engine ran (0-2 in evidence_cheetah_queries.yml, 3-6 in engine_lemur_cheetah.yml).
    assert runs["lemur_batched_seqwarmup"][0].seeds == (0, 1, 2, 3, 4, 5, 6)


def test_the_three_turn_warmup_runs_differ_from_the_six_turn_ones_only_in_their_warmup_turns():
    six = configs(EXPERIMENTS / "engine_seqwarmup_cheetah.yml")
    three = configs(EXPERIMENTS / "engine_seqwarmup3_cheetah.yml")
    for a, b in (("lemur_batched_seqwarmup", "lemur_batched_seqwarmup3"), ("batched_seqwarmup", "batched_seqwarmup3")):
        assert differing(six[a][1], three[b][1]) == {"population.warmup_turns"}
        assert three[b][1].population.warmup_turns == 3 and three[b][0].seeds == six[a][0].seeds


def test_the_three_turn_evidence_runs_were_written_by_that_file():
    """Each committed three-turn run: the file's seed, algorithm and engine settings, a finished 60k-step result."""
    runs_dir = EXPERIMENTS.parent / "docs" / "evidence" / "engine" / CHEETAH / "runs"
    for name, (entry, config) in configs(EXPERIMENTS / "engine_seqwarmup3_cheetah.yml").items():
        for seed in entry.seeds:
            folder = runs_dir / f"{name}_s{seed}"
            written = yaml.safe_load((folder / "config.yml").read_text())["population"]
            assert (written["engine"], written["warmup_turns"], written["warmup_engine"]) == ("batched", 3, "sequential")
            results = json.loads((folder / "results.json").read_text())
            assert (results["seed"], results["algo"], results["env"]) == (seed, entry.algo, CHEETAH), folder
            assert results["env_steps"] >= config.n_timesteps and results["hypervolume"] > 0, folder
