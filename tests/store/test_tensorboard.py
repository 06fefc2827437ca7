"""TensorBoard event files: scalars per seed at env_steps, the config, resume; and
TensorBoard's own reader agrees.

The event files are read back with a small record parser (tensorboardX ships no reader):
each record is `uint64 length, uint32 masked crc(length), data, uint32 masked crc(data)`,
`data` an `Event` protobuf. Like TensorBoard, the reader applies a `SessionLog.START` at step
`s` by dropping what earlier events logged at steps `>= s`, and keeps the last value per step.
"""

import dataclasses
import math
import struct

import numpy as np
import pytest

from jaxppo.presets import PRESETS
from jaxppo.store import metrics
from jaxppo.store.spec import RunSpec
from jaxppo.store.tensorboard import TAGS, TensorBoardLog

SPEC = RunSpec(PRESETS["fast"].config, PRESETS["fast"].hparams, seed=3, num_seeds=2)
STEPS_PER_UPDATE = 4096


def read_records(path):
    from tensorboardX.proto.event_pb2 import Event
    from tensorboardX.record_writer import masked_crc32c

    data = path.read_bytes()
    offset = 0
    while offset < len(data):
        header = data[offset : offset + 8]
        (length,) = struct.unpack("<Q", header)
        (header_crc,) = struct.unpack("<I", data[offset + 8 : offset + 12])
        assert header_crc == masked_crc32c(header)
        body = data[offset + 12 : offset + 12 + length]
        (body_crc,) = struct.unpack("<I", data[offset + 12 + length : offset + 16 + length])
        assert body_crc == masked_crc32c(body)
        offset += 16 + length
        event = Event()
        event.ParseFromString(body)
        yield event


def read_log(logdir):
    """`(scalars {tag: {step: value}}, other {tag: [summary values]})` of a TensorBoard run."""
    from tensorboardX.proto.event_pb2 import SessionLog

    files = sorted(p for p in logdir.iterdir() if "tfevents" in p.name)
    assert files, f"no event files in {logdir}"
    scalars: dict[str, dict[int, float]] = {}
    other: dict[str, list] = {}
    for path in files:
        for event in read_records(path):
            if event.HasField("session_log") and event.session_log.status == SessionLog.START:
                for series in scalars.values():
                    for step in [s for s in series if s >= event.step]:
                        del series[step]
            for value in event.summary.value:
                if value.HasField("simple_value"):
                    scalars.setdefault(value.tag, {})[event.step] = value.simple_value
                else:
                    other.setdefault(value.tag, []).append(value)
    return scalars, other


def make_rows(members, updates, chunk, wall_per_chunk=2.0, offset=0.0, start=1):
    """Synthetic metrics.csv rows of `members` ((combo, seed) pairs, or seeds), update-major,
    `chunk` updates sharing each chunk's wall_s."""
    rows = []
    for u in range(start, start + updates):
        wall = wall_per_chunk * ((u - 1) // chunk + 1)
        for member in members:
            combo, seed = (0, member) if isinstance(member, int) else member
            row = {name: 0.0 for name in metrics.COLUMNS}
            row.update(
                combo=combo,
                seed=seed,
                update=u,
                env_steps=u * STEPS_PER_UPDATE,
                wall_s=f"{wall:.3f}",  # the driver's rows hold strings here
                episode_return=math.nan if u == 1 else -1000.0 + 10 * u + seed + offset,
                policy_loss=0.01 * u + offset,
                value_loss=100.0 / u,
                entropy=1.4 - 0.01 * u,
                approx_kl=0.001 * seed,
                clip_frac=0.1,
                explained_variance=0.5,
                learning_rate=3e-4,
            )
            rows.append(row)
    return rows


def chunks(rows, seeds, chunk):
    size = chunk * len(seeds)
    return [rows[i : i + size] for i in range(0, len(rows), size)]


def test_two_seeds_one_series_each(tmp_path):
    seeds = SPEC.seeds
    rows = make_rows(seeds, updates=6, chunk=3)
    with TensorBoardLog(tmp_path, SPEC.members, SPEC.to_json()) as log:
        assert log.open
        for part in chunks(rows, seeds, 3):
            log.write(part)
    assert sorted(p.name for p in (tmp_path / "tb").iterdir()) == ["seed-3", "seed-4"]
    for seed in seeds:
        scalars, other = read_log(tmp_path / "tb" / f"seed-{seed}")
        mine = [r for r in rows if r["seed"] == seed]
        for column, tag in TAGS.items():
            expected = {
                r["env_steps"]: float(np.float32(r[column]))
                for r in mine
                if math.isfinite(r[column])
            }
            assert scalars[tag] == pytest.approx(expected), tag
        assert STEPS_PER_UPDATE not in scalars["charts/episodic_return"]  # NaN: left out
        # SPS once per chunk, at its last update: 3 updates of 4096 steps in 2 s.
        assert scalars["charts/SPS"] == pytest.approx(
            {3 * STEPS_PER_UPDATE: 3 * STEPS_PER_UPDATE / 2.0, 6 * STEPS_PER_UPDATE: 6144.0}
        )
        (text,) = other["config/text_summary"]
        table = text.tensor.string_val[0].decode()
        lr = SPEC.hparams.lr
        assert table.startswith("| field | value |") and f"| lr | `{lr}` |" in table
        (start,) = other["_hparams_/session_start_info"]
        from tensorboardX.proto.plugin_hparams_pb2 import HParamsPluginData

        hparams = HParamsPluginData.FromString(start.metadata.plugin_data.content)
        values = hparams.session_start_info.hparams
        assert values["seed"].number_value == seed
        assert values["lr"].number_value == pytest.approx(lr)
        assert values["hidden_sizes"].string_value == "[64, 64]"
        assert values["activation"].string_value == "tanh"
        assert "_hparams_/experiment" in other


def test_one_seed_writes_into_tb(tmp_path):
    rows = make_rows((0,), updates=4, chunk=2)
    log = TensorBoardLog(tmp_path, (0,), SPEC.to_json())
    log.write(rows)  # several chunks at once: SPS per chunk all the same
    log.close()
    log.close()  # twice is fine
    log.write(rows)  # and writing after close does nothing
    assert not [p for p in (tmp_path / "tb").iterdir() if p.is_dir()]
    with TensorBoardLog(tmp_path / "shard", (5,), SPEC.to_json(), name_agents=True) as log:
        log.write(make_rows((5,), updates=1, chunk=1))
    assert read_log(tmp_path / "shard" / "tb" / "seed-5")[0]["losses/value_loss"] == {4096: 100.0}
    scalars, _ = read_log(tmp_path / "tb")
    assert sorted(scalars["losses/value_loss"]) == [u * STEPS_PER_UPDATE for u in range(1, 5)]
    assert scalars["charts/SPS"] == pytest.approx({2 * 4096: 4096.0, 4 * 4096: 4096.0})


def test_resume_replaces_what_the_checkpoint_did_not_keep(tmp_path):
    seeds = SPEC.seeds
    first = make_rows(seeds, updates=9, chunk=3)
    log = TensorBoardLog(tmp_path, seeds, SPEC.to_json())
    for part in chunks(first, seeds, 3):
        log.write(part)
    log.close()  # a kill after update 9's events, with the checkpoint at update 3
    kept = first[: 3 * len(seeds)]
    again = make_rows(seeds, updates=6, chunk=3, offset=0.5, start=4, wall_per_chunk=4.0)
    for row in again:
        row["wall_s"] = f"{float(row['wall_s']) - 2.0:.3f}"  # continues from kept's 2.0 s
    log = TensorBoardLog(tmp_path, seeds, SPEC.to_json(), previous_rows=kept)
    for part in chunks(again, seeds, 3):
        log.write(part)
    log.close()
    for seed in seeds:
        scalars, other = read_log(tmp_path / "tb" / f"seed-{seed}")
        policy = scalars["losses/policy_loss"]
        assert sorted(policy) == [u * STEPS_PER_UPDATE for u in range(1, 10)]
        assert policy[3 * 4096] == pytest.approx(0.03)  # kept from the first process
        assert policy[4 * 4096] == pytest.approx(0.54)  # rewritten by the resumed one
        # SPS of the first resumed chunk measures from the last kept row (update 3, 2 s).
        assert scalars["charts/SPS"][6 * 4096] == pytest.approx(3 * 4096 / 4.0)
        assert len(other["config/text_summary"]) == 1  # the config is written once


def test_resume_without_kept_rows_hides_earlier_events(tmp_path):
    rows = make_rows((0,), updates=2, chunk=1)
    with TensorBoardLog(tmp_path, (0,), SPEC.to_json()) as log:
        log.write(rows)
    with TensorBoardLog(tmp_path, (0,), SPEC.to_json()) as log:  # no checkpoint survived
        log.write(rows[:1])
    scalars, other = read_log(tmp_path / "tb")
    assert sorted(scalars["losses/value_loss"]) == [4096]
    # The first config went with the purge at step 0; the second process wrote it again.
    assert len(other["config/text_summary"]) == 2


def test_tensorboard_reads_the_same(tmp_path):
    """TensorBoard's own reader (the test extra installs it) agrees with the parser above."""
    from tensorboard.backend.event_processing import event_accumulator

    seeds = SPEC.seeds
    first = make_rows(seeds, updates=6, chunk=3)
    with TensorBoardLog(tmp_path, seeds, SPEC.to_json()) as log:
        log.write(first)
    with TensorBoardLog(tmp_path, seeds, SPEC.to_json(), previous_rows=first[:6]) as log:
        log.write(make_rows(seeds, updates=3, chunk=3, offset=0.5, start=4))
    for seed in seeds:
        logdir = tmp_path / "tb" / f"seed-{seed}"
        acc = event_accumulator.EventAccumulator(str(logdir))
        acc.Reload()
        scalars, _ = read_log(logdir)
        for tag in (*TAGS.values(), "charts/SPS"):
            events = acc.Scalars(tag)
            assert {e.step: e.value for e in events} == pytest.approx(scalars[tag]), tag
            assert len(events) == len(scalars[tag])


def test_logs_opened_within_one_second_are_read_in_order(tmp_path):
    """Twelve resumes in a row: each file sorts after the one before (no `.10` before `.9`)."""
    rows = make_rows((0,), updates=12, chunk=1)
    for k in range(12):
        kept = rows[:k]
        with TensorBoardLog(tmp_path, (0,), SPEC.to_json(), previous_rows=kept) as log:
            log.write([dict(row, value_loss=float(k)) for row in rows[k:]])
    scalars, _ = read_log(tmp_path / "tb")
    # Update u was last written by resume u - 1.
    assert scalars["losses/value_loss"] == {u * 4096: float(u - 1) for u in range(1, 13)}


def test_a_sweep_has_one_run_per_combination_and_seed(tmp_path):
    """Each agent's hparams are its combination's, so TensorBoard's HParams tab compares them."""
    from tensorboardX.proto.plugin_hparams_pb2 import HParamsPluginData

    spec = dataclasses.replace(SPEC, sweep=((("lr", 0.001),), (("lr", 0.003),)))
    rows = make_rows(spec.members, updates=2, chunk=1)
    with TensorBoardLog(tmp_path, spec.members, spec.to_json()) as log:
        log.write(rows)
    for combo, seed in spec.members:
        logdir = tmp_path / "tb" / f"combo-{combo}" / f"seed-{seed}"
        scalars, other = read_log(logdir)
        kl = 0.001 * seed
        assert scalars["losses/approx_kl"] == pytest.approx({4096: kl, 8192: kl})
        (start,) = other["_hparams_/session_start_info"]
        values = HParamsPluginData.FromString(start.metadata.plugin_data.content)
        hparams = values.session_start_info.hparams
        assert hparams["lr"].number_value == pytest.approx((0.001, 0.003)[combo])
        assert hparams["combo"].number_value == combo and hparams["seed"].number_value == seed


def test_tags_are_cleanrls(tmp_path):
    """The tags CleanRL's PPO writes, so one dashboard compares both libraries' curves."""
    with TensorBoardLog(tmp_path, (0,), SPEC.to_json()) as log:
        log.write(make_rows((0,), updates=3, chunk=3))
    scalars, _ = read_log(tmp_path / "tb")
    assert set(scalars) == {
        "charts/episodic_return",
        "charts/SPS",
        "charts/learning_rate",
        "losses/value_loss",
        "losses/policy_loss",
        "losses/entropy",
        "losses/approx_kl",
        "losses/clipfrac",
        "losses/explained_variance",
    }


def test_rewritten_log_is_one_runs_log_and_never_doubles(tmp_path):
    """A merged run's `tb/` (`rewrite_log`): the series one process writes, one per seed, in
    TensorBoard's own reader; a second merge (after a resume) replaces, never appends, and a
    killed merge's leftover is removed."""
    from tensorboard.backend.event_processing import event_accumulator

    from jaxppo.store.tensorboard import MERGE_PREFIX, rewrite_log

    seeds = SPEC.seeds
    rows = make_rows(seeds, updates=6, chunk=3)
    one = tmp_path / "one"
    with TensorBoardLog(one, seeds, SPEC.to_json()) as log:
        for part in chunks(rows, seeds, 3):
            log.write(part)
    merged = tmp_path / "merged"
    (merged / f"{MERGE_PREFIX}stale").mkdir(parents=True)  # a merge killed midway
    rewrite_log(merged, seeds, SPEC.to_json(), rows[:6])
    rewrite_log(merged, seeds, SPEC.to_json(), rows)  # merged again, after a resume
    assert sorted(p.name for p in merged.iterdir()) == ["tb"]
    assert sorted(p.name for p in (merged / "tb").iterdir()) == [f"seed-{s}" for s in seeds]
    for seed in seeds:
        logdir = merged / "tb" / f"seed-{seed}"
        assert len([p for p in logdir.iterdir() if "tfevents" in p.name]) == 1
        acc = event_accumulator.EventAccumulator(str(logdir))
        acc.Reload()
        expected, _ = read_log(one / "tb" / f"seed-{seed}")
        assert set(acc.Tags()["scalars"]) == set(expected)
        for tag, series in expected.items():
            events = acc.Scalars(tag)
            assert [e.step for e in events] == sorted(series), tag  # each step once
            assert [e.value for e in events] == pytest.approx([series[s] for s in sorted(series)])
        # Stamped with the rows' own times: 2 s of wall_s per chunk, 2 s apart in TensorBoard.
        times = [e.wall_time for e in acc.Scalars(TAGS["policy_loss"])]
        assert times[3] - times[0] == pytest.approx(2.0, abs=0.01)
