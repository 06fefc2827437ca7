"""The article reference of `jaxppo check --full`: its statistics, its orchestration, and (where
the torch peer venv exists) the whole section at a tiny budget."""

import numpy as np
import pytest

from jaxppo.check import suite
from jaxppo.harness import article, peers
from jaxppo.harness.addendum import CURVE_LABEL, ArticleAddendum

TINY = article.ArticlePlan(total_steps=4096, seeds=2, eval_episodes=5)
STAT_KEYS = {
    "difference of means",
    "95% CI of the difference (Welch)",
    "Welch t",
    "Welch df",
    "Welch p",
    "KS D",
    "KS p",
}


def test_compare_finds_samples_of_one_distribution_indistinguishable():
    rng = np.random.default_rng(0)
    same, figures = article.compare(rng.normal(-200, 20, 5), rng.normal(-200, 20, 5))
    assert set(figures) == STAT_KEYS
    assert same and figures["Welch p"] > 0.05 and figures["KS p"] > 0.05
    low, high = (float(x) for x in figures["95% CI of the difference (Welch)"][1:-1].split(","))
    assert low < 0 < high


def test_compare_detects_a_shift():
    rng = np.random.default_rng(1)
    same, figures = article.compare(rng.normal(-200, 5, 5), rng.normal(-400, 5, 5))
    assert not same
    assert figures["Welch p"] < 0.05 and figures["KS p"] < 0.05
    assert figures["difference of means"] == pytest.approx(200, abs=15)
    low, _ = (float(x) for x in figures["95% CI of the difference (Welch)"][1:-1].split(","))
    assert low > 0


def test_run_on_cores_gives_each_job_one_core_and_keeps_the_order():
    jobs = [lambda cpus, i=i: {"job": i, "cpus": cpus} for i in range(5)]
    rows = article.run_on_cores(jobs, [3, 7])
    assert [r["job"] for r in rows] == list(range(5))
    assert all(len(r["cpus"]) == 1 and r["cpus"] <= {3, 7} for r in rows)


def test_torch_run_asks_for_the_seed_and_the_evaluation():
    run = article.torch_run(TINY, seed=3)
    assert run.name == "torch" and run.script == "torch_article.py"
    assert run.args == ("--total-steps", "4096", "--seed", "3", "--eval-episodes", "5")


def test_sections_are_not_run_without_the_torch_venv(tmp_path):
    (tmp_path / "setup.sh").write_text("")
    sections = article.sections(TINY, tmp_path / "out", peers_dir=tmp_path)
    assert [s.passed for s in sections] == [True, True]
    assert all(s.line().startswith("NOT RUN") for s in sections)
    assert f"{tmp_path / 'setup.sh'} torch" in sections[0].figures["reason"]
    other = article.sections(TINY, tmp_path / "out", peers_dir=tmp_path, env_kwargs=(("g", 9.8),))
    assert "default Pendulum-v1" in other[0].figures["reason"]


def test_the_addendum_covers_the_default_pendulum_alone(tmp_path):
    (tmp_path / "setup.sh").write_text("")  # a peers folder without the torch venv
    addendum = ArticleAddendum(TINY, peers_dir=tmp_path)
    assert addendum.curves("CartPole-v1", ()) == {}
    assert addendum.sections(tmp_path / "out", "CartPole-v1", ()) == []
    assert addendum.curves("Pendulum-v1", ()) == {}  # no torch venv: no curve to add
    assert addendum.curves("Pendulum-v1", (("g", 9.8),)) == {}
    sections = addendum.sections(tmp_path / "out", "Pendulum-v1", ())
    assert [s.line().split()[:2] for s in sections] == [["NOT", "RUN"]] * 2
    assert ArticleAddendum().plan == article.ArticlePlan()
    assert article.ArticlePlan().total_steps == 1_000_000 and article.ArticlePlan().seeds == 5


def _stand_in_torch_venv(peers_dir, script: str) -> None:
    """A torch peer venv in `peers_dir` whose Python is the shell `script`."""
    python = peers.peer_python(peers_dir, "torch")
    python.parent.mkdir(parents=True)
    python.write_text("#!/bin/sh\n" + script)
    python.chmod(0o755)


def test_the_addendum_adds_the_torch_curve_where_the_venv_runs(tmp_path):
    # Its "trainer" writes a two-episode curve.
    _stand_in_torch_venv(
        tmp_path,
        'while [ "$1" != "--curve" ]; do shift; done\n'
        'printf "env_steps,return\\n200,-1200.5\\n400,-900.25\\n" > "$2"\n',
    )
    curves = ArticleAddendum(TINY, peers_dir=tmp_path).curves("Pendulum-v1", ())
    [(steps, returns)] = curves[CURVE_LABEL]
    assert steps.tolist() == [200, 400] and returns.tolist() == [-1200.5, -900.25]


def test_plot_and_report_show_the_three_distributions(tmp_path):
    groups = {
        article.TORCH_LABEL: np.array([-180.0, -200.0, -190.0]),
        article.NO_FIX_LABEL: np.array([-185.0, -195.0, -170.0]),
        article.FIX_LABEL: np.array([-160.0, -150.0, -165.0]),
    }
    article.plot(groups, tmp_path / article.PLOT, 100)
    assert (tmp_path / article.PLOT).stat().st_size > 1000
    section = article.ArticleSection(
        article.TITLE, True, {"Welch p": 0.5}, data={"plot": article.PLOT}
    )
    info = article.ArticleSection(article.FIX_TITLE, True, {}, label="INFO", verdict="v")
    text = suite._render([section, info], "full", 1.0, tmp_path)
    assert f"]({article.PLOT})" in text
    assert f"## INFO  {article.FIX_TITLE}: v" in text
    assert f"## PASS  {article.TITLE}" in text


def _check_tiny_sections(sections, out):
    main, info = sections
    assert isinstance(main.passed, bool) and info.passed
    assert STAT_KEYS <= set(main.figures) and STAT_KEYS <= set(info.figures)
    assert info.figures["verdict"] == info.verdict
    assert info.verdict.startswith(("significant", "no significant"))
    assert main.line().startswith("PASS" if main.passed else "FAIL")
    assert info.line().startswith("INFO")
    assert set(main.data["returns"]) == {
        article.TORCH_LABEL,
        article.NO_FIX_LABEL,
        article.FIX_LABEL,
    }
    assert all(len(v) == TINY.seeds for v in main.data["returns"].values())
    assert (out / article.PLOT).is_file()


@pytest.mark.slow  # the check's article sections, jaxppo's side trained for real
def test_the_sections_with_a_stand_in_torch_peer(tmp_path):
    """The whole orchestration in CI: a shell script stands in for the torch venv's Python
    (it prints the JSON row the real trainer prints); jaxppo's side trains for real."""
    (tmp_path / "setup.sh").write_text("")
    _stand_in_torch_venv(
        tmp_path,
        "seed=0\n"
        'while [ $# -gt 0 ]; do [ "$1" = --seed ] && seed=$2; shift; done\n'
        'echo "{\\"steps\\": 4096, \\"train_s\\": 2.0, \\"steady_sps\\": 2048.0, '
        '\\"final_eval_return\\": -125$seed.5}"\n',
    )
    out = tmp_path / "out"
    sections = article.sections(TINY, out, peers_dir=tmp_path)
    _check_tiny_sections(sections, out)
    assert sections[0].data["returns"][article.TORCH_LABEL].tolist() == [-1250.5, -1251.5]


@pytest.mark.slow
def test_the_sections_at_a_tiny_budget_against_the_real_torch_trainer(tmp_path):
    peers_dir = peers.find_peers_dir()
    if peers_dir is None or not peers.peer_python(peers_dir, "torch").is_file():
        pytest.skip("no torch peer venv (bash benchmarks/peers/setup.sh torch)")
    out = tmp_path / "out"
    _check_tiny_sections(article.sections(TINY, out, peers_dir=peers_dir), out)


def test_jaxppo_check_adds_the_article_in_its_full_mode_alone(monkeypatch, tmp_path):
    import argparse

    from jaxppo.check import suite as check
    from jaxppo.cli import commands
    from jaxppo.system import compile_cache

    given = {}

    def run(mode, *args, addendum=None, **kwargs):
        given[mode] = addendum
        return True, ""

    monkeypatch.setattr(check, "run", run)
    monkeypatch.setattr(compile_cache, "enable", lambda: None)
    for mode in (None, "quick"):  # no flag: the full check
        args = argparse.Namespace(mode=mode, out=tmp_path, run=None, env_kwargs=(), env="x")
        assert commands.run_check(args) == 0
    assert isinstance(given["full"], ArticleAddendum) and given["quick"] is None
