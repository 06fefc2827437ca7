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
