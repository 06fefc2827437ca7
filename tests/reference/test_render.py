"""`jaxppo eval RUN --render FILE`: one deterministic episode drawn by gymnasium's renderer."""

import dataclasses
import importlib.util
import json
import re
import sys

import numpy as np
import pytest

pytest.importorskip("pygame", reason="rendering needs pygame (pip install -e '.[render]')")

import gymnasium  # noqa: E402
from PIL import Image  # noqa: E402

import jaxppo  # noqa: E402
from jaxppo.analysis.policy import Policy, load_run  # noqa: E402
from jaxppo.cli import main  # noqa: E402
from jaxppo.config import Config, HyperParams  # noqa: E402
from jaxppo.errors import ConfigError
from jaxppo.reference import render  # noqa: E402

TINY = Config(
    total_steps=1024, num_envs=4, num_steps=64, minibatch_size=64, num_epochs=1, hidden_sizes=(8,)
)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("render") / "run"
    jaxppo.train(TINY, HyperParams(), out_dir=out, num_seeds=2, processes=1, progress=False)
    return out


def played(run_dir, trained_seed, reset_seed, steps=None):
    """The same episode played without rendering: its return, and the frame after `steps`."""
    run = load_run(run_dir)
    policy = Policy(run.config, run.seed_state(trained_seed))
    env = gymnasium.make("Pendulum-v1", render_mode="rgb_array")
    obs, _ = env.reset(seed=reset_seed)
    total, done, t, frame = 0.0, False, 0, None
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total += float(reward)
        t += 1
        done = terminated or truncated
        if t == steps:
            frame = env.render()
    env.close()
    return total, frame


def gif_frames(path):
    with Image.open(path) as im:
        frames, durations = [], []
        for i in range(im.n_frames):
            im.seek(i)
            frames.append(np.asarray(im.convert("RGB")))
            durations.append(im.info["duration"])
    return frames, durations


def one_line(text):
    return text.count("\n") == 1 and "Traceback" not in text


def test_gif_of_one_episode(run_dir, tmp_path, capsys):
    out = tmp_path / "episode.gif"
    assert main(["eval", str(run_dir), "--render", str(out), "--seed", "1"]) == 0
    printed = capsys.readouterr().out
    frames, durations = gif_frames(out)
    # gymnasium's 500 x 500 scene over the caption's band (below it, not over it).
    assert len(frames) == 200 and frames[0].shape[1:] == (500, 3) and frames[0].shape[0] > 500
    # GIF durations are whole centiseconds: 30 and 40 ms, averaging 30 fps.
    assert set(durations) <= {30, 40}
    assert len(frames) / (sum(durations) / 1000) == pytest.approx(30, abs=0.05)
    expected, frame_100 = played(run_dir, trained_seed=0, reset_seed=1, steps=100)
    assert f"episode return {expected:.1f}" in printed and str(out) in printed
    # Frame 100 is gymnasium's drawing after step 100 (below the label; up to the palette).
    below = slice(60, 500)
    diff = np.abs(frames[99][below].astype(int) - frame_100[below].astype(int))
    assert diff.mean() < 2.0
    assert (frames[99][:40] < 100).any()  # the label is drawn at the top
    assert not np.array_equal(frames[0], frames[-1])


def test_first_frame_names_the_run_env_and_seeds(run_dir, tmp_path, capsys):
    out = tmp_path / "episode.gif"
    argv = ["eval", str(run_dir), "--render", str(out), "--seed", "3", "--render-seed", "1"]
    assert main([*argv, "--json"]) == 0
    caption = json.loads(capsys.readouterr().out)["caption"]
    assert caption == [f"run {run_dir.name}", "Pendulum-v1, trained seed 1, reset seed 3"]
    frames, _ = gif_frames(out)
    # gymnasium's own frames after steps 1 and 2: the caption's band is below the scene,
    # which it leaves whole, and only the first frame's band holds it.
    plain = [played(run_dir, trained_seed=1, reset_seed=3, steps=t)[1] for t in (1, 2)]
    foot = slice(440, 500)  # the scene's own foot

    def foot_diff(a, b):
        return np.abs(a[foot].astype(int) - b[foot].astype(int)).mean()

    assert foot_diff(frames[0], plain[0]) < 2.0 and foot_diff(frames[1], plain[1]) < 2.0
    first_band, second_band = frames[0][500:], frames[1][500:]
    assert (first_band < 100).any()  # the caption's text
    assert (second_band == second_band[0, 0]).all()  # a blank band of the same height
    # Without a run name or trained seed (a script's call): the env and the reset seed.
    run = load_run(run_dir)
    result = render.render_episode(
        run.config, Policy(run.config, run.seed_state(0)), tmp_path / "e.gif", seed=5
    )
    assert result.caption == ("Pendulum-v1, reset seed 5",)


def test_drawn_return_is_the_episode_return(run_dir, tmp_path):
    run = load_run(run_dir)
    result = render.render_episode(
        run.config, Policy(run.config, run.seed_state(1)), tmp_path / "e.gif", seed=4
    )
    expected, _ = played(run_dir, trained_seed=1, reset_seed=4)
    assert result.episode_return == pytest.approx(expected, abs=1e-6)
    assert result.frames == len(result.labels) == 200 and result.fps == 30
    assert result.labels[0].startswith("step 1/200")
    last = re.fullmatch(r"step 200/200\s+return (-?\d+\.\d)", result.labels[-1])
    assert last and float(last.group(1)) == round(expected, 1)


def test_render_seed_picks_the_trained_seed(run_dir, tmp_path, capsys):
    for seed in (0, 1):
        argv = ["eval", str(run_dir), "--render", str(tmp_path / f"s{seed}.gif"), "--seed", "2"]
        assert main([*argv, "--render-seed", str(seed), "--json"]) == 0
        printed = json.loads(capsys.readouterr().out)
        expected, _ = played(run_dir, trained_seed=seed, reset_seed=2)
        assert printed["episode_return"] == pytest.approx(expected, abs=1e-6)
    assert main(["eval", str(run_dir), "--render", str(tmp_path / "x.gif"), "--render-seed", "7"])
    err = capsys.readouterr().err
    assert one_line(err) and "seed 7 is not among them" in err


def test_render_size_scales_the_frames(run_dir, tmp_path, capsys):
    out = tmp_path / "small.gif"
    assert main(["eval", str(run_dir), "--render", str(out), "--render-size", "250"]) == 0
    frames, _ = gif_frames(out)
    band = render.caption_band(250, ("a", "b")).shape[0]  # the caption's two lines
    assert frames[0].shape == (250 + band, 250, 3)


@pytest.mark.skipif(
    importlib.util.find_spec("imageio_ffmpeg") is None, reason="needs imageio-ffmpeg"
)
@pytest.mark.filterwarnings("ignore:os.fork:RuntimeWarning")  # reading back runs ffmpeg
def test_mp4(run_dir, tmp_path):
    import imageio.v2 as imageio

    out = tmp_path / "episode.mp4"
    assert main(["eval", str(run_dir), "--render", str(out), "--render-size", "250"]) == 0
    reader = imageio.get_reader(out)
    assert reader.get_meta_data()["fps"] == 30
    assert sum(1 for _ in reader) == 200


def test_mp4_without_imageio_ffmpeg_is_refused(run_dir, tmp_path, monkeypatch, capsys):
    real = importlib.util.find_spec

    def find_spec(name, *args):
        return None if name == "imageio_ffmpeg" else real(name, *args)

    monkeypatch.setattr(importlib.util, "find_spec", find_spec)
    out = tmp_path / "episode.mp4"
    assert main(["eval", str(run_dir), "--render", str(out)]) == 2
    err = capsys.readouterr().err
    assert one_line(err) and "imageio-ffmpeg" in err and not out.exists()


def test_missing_pygame_is_refused(run_dir, tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "pygame", None)  # `import pygame` raises ImportError
    out = tmp_path / "episode.gif"
    assert main(["eval", str(run_dir), "--render", str(out)]) == 2
    err = capsys.readouterr().err
    assert one_line(err) and "pygame" in err and ".[render]" in err and not out.exists()


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--render", "episode.png"], ".gif or an .mp4"),
        (["--render", "no/such/folder/e.gif"], "no folder"),
        (["--render", "e.gif", "--stochastic"], "deterministic"),
        (["--render", "e.gif", "--render-size", "5"], "--render-size"),
        (["--render-seed", "1"], "goes with --render"),
    ],
)
def test_bad_render_flags_are_one_line(run_dir, tmp_path, monkeypatch, capsys, extra, message):
    monkeypatch.chdir(tmp_path)
    assert main(["eval", str(run_dir), *extra]) == 2
    err = capsys.readouterr().err
    assert one_line(err) and message in err


def test_brax_envs_are_refused():
    with pytest.raises(ConfigError, match="brax") as info:
        render.check_renderable("brax:ant")
    assert "\n" not in str(info.value)


def test_env_kwargs_are_respected_or_refused(run_dir, tmp_path):
    run = load_run(run_dir)
    state = Policy(run.config, run.seed_state())
    lighter = dataclasses.replace(run.config, env_kwargs=(("g", 2.0),))
    moon = render.render_episode(lighter, state, tmp_path / "g.gif", seed=1)
    earth = render.render_episode(run.config, state, tmp_path / "e.gif", seed=1)
    assert moon.episode_return != pytest.approx(earth.episode_return)
    shorter = dataclasses.replace(run.config, env_kwargs=(("max_episode_steps", 50),))
    assert render.render_episode(shorter, state, tmp_path / "s.gif", seed=1).frames == 50
    stronger = dataclasses.replace(run.config, env_kwargs=(("max_torque", 3.0),))
    with pytest.raises(ConfigError, match="max_torque") as info:
        render.render_episode(stronger, state, tmp_path / "t.gif", seed=1)
    assert "\n" not in str(info.value) and not (tmp_path / "t.gif").exists()


def test_the_label_reads_on_a_dark_scene_and_a_light_one():
    """The step and return were drawn black, lost on a night sky: white, outlined in black."""
    for shade in (0, 255):
        frame = np.full((400, 600, 3), shade, np.uint8)
        top = render.annotate(frame, "step 1/500   return 1.0", None)[:40]
        assert (top > 200).all(axis=-1).any() and (top < 55).all(axis=-1).any()


def test_an_episodes_frames_are_held_compressed_and_read_back_whole():
    """Every frame of an episode was held raw, twice or more, until the GIF was written."""
    rng = np.random.default_rng(0)
    frames, raw = render.Frames(), []
    for t in range(50):
        frame = np.full((400, 600, 3), 255, np.uint8)  # a scene: mostly background
        frame[150 + t : 250 + t, 280:320] = rng.integers(0, 255, 3, dtype=np.uint8)
        frames.append(frame)
        raw.append(frame)
    assert len(frames) == 50 and frames.nbytes < 0.02 * sum(f.nbytes for f in raw)
    assert all(np.array_equal(a, b) for a, b in zip(frames, raw, strict=True))
    frames.caption(("run r", "CartPole-v1, reset seed 0"))
    first, second = frames[0], frames[1]
    assert first.shape == second.shape and first.shape[0] > 400
    assert np.array_equal(first[:400], raw[0]) and (first[400:] < 100).any()
    assert (second[400:] == second[400, 0]).all()  # the others' bands are blank


def test_a_recurrent_policy_is_drawn_with_its_state_carried_from_a_fresh_start(tmp_path):
    config = dataclasses.replace(TINY, env="CartPole-v1", memory="gru")
    jaxppo.train(config, HyperParams(), out_dir=tmp_path / "run", progress=False)
    run = load_run(tmp_path / "run")
    policy = Policy(run.config, run.seed_state(0))
    policy(np.zeros(4, np.float32))  # a state left over from elsewhere: the episode forgets it
    result = render.render_episode(run.config, policy, tmp_path / "e.gif", seed=3)
    policy.reset()
    env = gymnasium.make("CartPole-v1")
    obs, _ = env.reset(seed=3)
    total, done = 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(policy(obs))
        total, done = total + float(reward), terminated or truncated
    assert result.episode_return == total and result.frames == total
