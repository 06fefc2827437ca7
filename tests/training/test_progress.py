"""The progress line names its return: the last chunk's episodes, not the final return."""

import io

from jaxppo.training.progress import Progress


def test_plain_progress_line_says_recent_return():
    stream = io.StringIO()  # not a terminal: plain lines
    bar = Progress(1000, stream=stream, interval_s=0.0)
    bar.update(1000, sps=12_345.6, episode_return=-150.25)
    bar.close()
    assert stream.getvalue() == (
        "train: 1,000/1,000 steps (100%), SPS 12,346 recent return -150.2\n"
    )


def test_log_every_prints_one_plain_line_per_n_updates():
    from jaxppo.training.progress import UpdateLog

    stream = io.StringIO()  # not a terminal
    log = UpdateLog(2, 5, Progress(5 * 100, stream=stream, enabled=False))

    def rows(update, returns):
        return [
            {"update": update, "env_steps": update * 100, "episode_return": r,
             "policy_loss": 0.01 * update, "value_loss": 2.0, "entropy": 1.25}
            for r in returns
        ]  # fmt: skip

    log.write(rows(1, [-10.0, float("nan")]) + rows(2, [-20.0, -30.0]), sps=1234.5)
    log.write(rows(3, [float("nan")] * 2) + rows(4, [float("nan")] * 2), sps=2000.0)
    log.write(rows(5, [-5.0, -7.0]), sps=2100.0)  # the last update always has its line
    assert stream.getvalue().splitlines() == [
        "update 2/5 | env steps 200 | recent return -20.0 | policy loss 0.02 | value loss 2 | "
        "entropy 1.25 | SPS 1,234",
        "update 4/5 | env steps 400 | recent return nan | policy loss 0.04 | value loss 2 | "
        "entropy 1.25 | SPS 2,000",
        "update 5/5 | env steps 500 | recent return -6.0 | policy loss 0.05 | value loss 2 | "
        "entropy 1.25 | SPS 2,100",
    ]


def test_train_log_every_prints_its_lines(tmp_path, capsys):
    import dataclasses

    from jaxppo.config import HyperParams
    from jaxppo.training.trainer import train
    from tests.helpers import SMALL

    config = dataclasses.replace(SMALL, total_steps=8 * 256)  # 8 updates
    train(config, HyperParams(), out_dir=tmp_path / "run", progress=False, log_every=3)
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith("update ")]
    assert [line.split(" | ")[0] for line in lines] == ["update 3/8", "update 6/8", "update 8/8"]
    assert all("recent return" in line and "SPS" in line for line in lines)


def test_log_every_must_be_positive(capsys):
    from jaxppo.cli import main

    assert main(["train", "--log-every", "0"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "--log-every" in err and "Traceback" not in err
