"""The brax-task benchmark rows: jaxppo's whole process, and the peer's refusal without a venv."""

import pytest

from jaxppo.harness import brax_task


def test_peer_row_without_its_venv_says_how_to_build_it(tmp_path):
    (tmp_path / "setup.sh").write_text("")
    row = brax_task.peer_brax_task(tmp_path, "brax:inverted_pendulum", 4096)
    assert "no venv" in row["error"] and "setup.sh brax" in row["error"]
    assert "no venv" in brax_task.table([row])


@pytest.mark.slow
def test_jaxppo_row_on_brax_fast():
    pytest.importorskip("brax", reason="needs the brax extra: pip install -e '.[brax]'")
    row = brax_task.measure_brax_task(
        "brax:fast", total_steps=2 * 4096, eval_episodes=2, env_kwargs="episode_length=32"
    )
    assert row["steps"] == 2 * 4096 and row["system"] == "jaxppo"
    assert row["process_s"] > row["train_s"] > row["compile_s"] > 0 and row["steady_sps"] > 0
    assert row["final_return"] is not None and row["eval_return"] is not None
    assert "brax:fast" in brax_task.table([row])
