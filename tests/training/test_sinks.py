"""A script's own sinks get every chunk after the run's own outputs, in this process."""

import numpy as np
import pytest

from jaxppo.config import HyperParams
from jaxppo.errors import ConfigError
from jaxppo.store.run_folder import RunFolder
from jaxppo.training.trainer import train
from tests.helpers import TINY


class Recorder:
    """A sink that keeps what it was handed, and what the folder held when it was."""

    def __init__(self, folder=None, fail_at=None):
        self.chunks, self.closed, self.folder, self.fail_at = [], 0, folder, fail_at
        self.rows_on_disk = []

    def write(self, chunk):
        if self.folder is not None:  # the run's own files come first
            self.rows_on_disk.append(len(RunFolder(self.folder).read_metrics()[0]))
        self.chunks.append(chunk)
        if self.fail_at is not None and chunk.updates >= self.fail_at:
            raise RuntimeError("the sink broke")

    def close(self):
        self.closed += 1


def test_a_sink_gets_every_chunk_in_order_after_the_runs_files(tmp_path):
    sink = Recorder(tmp_path / "run")
    result = train(TINY, HyperParams(), 0, tmp_path / "run", progress=False, sinks=[sink])
    assert sink.closed == 1 and sink.chunks
    assert [c.updates for c in sink.chunks][-1] == TINY.num_updates
    rows = [row for c in sink.chunks for row in c.rows]
    on_disk, _ = RunFolder(tmp_path / "run").read_metrics()
    assert [(r["update"], r["seed"]) for r in rows] == [(r["update"], r["seed"]) for r in on_disk]
    assert sink.rows_on_disk == [c.updates for c in sink.chunks]  # written before it
    last = sink.chunks[-1]
    assert isinstance(last.state.params, np.ndarray)  # a host copy: the run goes on with its own
    np.testing.assert_array_equal(last.state.params, np.asarray(result.state.params))
    assert sum(c.env_steps for c in sink.chunks) == TINY.num_updates * TINY.batch_size


def test_a_failing_sink_stops_the_run_with_its_files_consistent(tmp_path):
    sink = Recorder(fail_at=1)
    with pytest.raises(RuntimeError, match="the sink broke"):
        train(TINY, HyperParams(), 0, tmp_path / "run", progress=False, sinks=[sink])
    assert sink.closed == 1
    folder = RunFolder(tmp_path / "run")
    rows, _ = folder.read_metrics()
    assert len(rows) == sink.chunks[-1].updates and folder.checkpoint_path.is_file()


def test_sinks_over_processes_are_refused_before_anything_is_written(tmp_path):
    with pytest.raises(ConfigError, match="sinks run in this process"):
        train(TINY, HyperParams(), 0, tmp_path / "run", num_seeds=2, processes=2,
              progress=False, sinks=[Recorder()])  # fmt: skip
    assert not (tmp_path / "run").exists()


class BreaksOnClose(Recorder):
    def close(self):
        super().close()
        raise RuntimeError("its close broke")


def test_a_sink_whose_close_raises_leaves_every_other_sink_closed(tmp_path):
    broken, after = BreaksOnClose(), Recorder()
    with pytest.raises(RuntimeError, match="its close broke"):
        train(TINY, HyperParams(), 0, tmp_path / "run", progress=False, sinks=[broken, after])
    assert broken.closed == 1 and after.closed == 1
    rows, _ = RunFolder(tmp_path / "run").read_metrics()
    assert len(rows) == TINY.num_updates  # the run had finished: its files are whole
