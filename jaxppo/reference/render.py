"""One episode of a trained policy, drawn by gymnasium's own renderer, as a GIF or an MP4.

`render_episode(run, "episode.gif", seed=1)` plays one deterministic episode of the run's
policy in `gymnasium.make(env_id, render_mode="rgb_array", ...)` (the env's twin, built with
`gym_env.make_gymnasium`, so env kwargs are respected and inexpressible ones refused; or a
`gym:<id>` env itself), from
`env.reset(seed=seed)`, and writes one frame per step: the state after the step, with the
torque just applied (gymnasium's arrow), the step number and the return so far. The first
frame's caption, at its foot, names the run, the env and the seeds, so a GIF passed around
still says what it shows. The frame rate is the env's `metadata["render_fps"]`.

Needs the `render` extra: pygame for gymnasium's renderer; a GIF is written with Pillow (one
palette for the whole episode), an MP4 with imageio and imageio-ffmpeg. What is missing is
refused in one line naming it, before any work.
"""

from __future__ import annotations

import importlib
import importlib.util
import os
import warnings
import zlib
from pathlib import Path
from typing import NamedTuple

import numpy as np

from jaxppo.errors import ConfigError, EnvFailed, env_call
from jaxppo.reference.gym_env import check_gymnasium_can_run, make_gymnasium

RENDER_EXTRA = "pip install -e '.[render]'"
FFMPEG_PACKAGE = "imageio-ffmpeg"
FORMATS = (".gif", ".mp4")
# Past 1024 pixels a GIF of a 200-step episode takes gigabytes to assemble and tens of MB on
# disk, for no detail that a smaller one lacks.
MIN_SIZE, MAX_SIZE = 64, 1024


class RenderResult(NamedTuple):
    path: Path
    frames: int
    fps: float
    episode_return: float
    labels: tuple[str, ...]  # the text drawn on each frame
    caption: tuple[str, ...]  # the lines drawn at the first frame's foot

    def to_json(self) -> dict:
        return {
            "path": str(self.path),
            "frames": self.frames,
            "fps": self.fps,
            "episode_return": self.episode_return,
            "caption": list(self.caption),
        }


DEFAULT_FPS = 30  # for an env whose metadata names no render_fps


def caption_lines(
    env_id: str, reset_seed: int, run_name: str | None = None, trained_seed: int | None = None
) -> tuple[str, ...]:
    """What the first frame says the episode is: the run (when named), the env, the trained
    seed whose policy plays (when given) and the seed of the episode's reset."""
    seeds = f"reset seed {reset_seed}"
    if trained_seed is not None:
        seeds = f"trained seed {trained_seed}, {seeds}"
    return (*([f"run {run_name}"] if run_name else []), f"{env_id}, {seeds}")


def check_renderable(env_id: str) -> None:
    """Refuses env ids gymnasium's renderer cannot draw (those without a twin, other than a
    `gym:` env itself), in one line."""
    check_gymnasium_can_run(env_id, "--render draws gymnasium's environments only")


def check_output(path: str | Path) -> str:
    """The output's format (".gif" or ".mp4") or a one-line refusal, before any work."""
    suffix = Path(path).suffix.lower()
    if suffix not in FORMATS:
        raise ConfigError(f"--render writes a .gif or an .mp4 file, got {str(path)!r}")
    if suffix == ".mp4":
        missing = [
            package
            for module, package in (("imageio", "imageio"), ("imageio_ffmpeg", FFMPEG_PACKAGE))
            if importlib.util.find_spec(module) is None
        ]
        if missing:
            raise ConfigError(
                f"writing .mp4 needs {' and '.join(missing)} (pip install {' '.join(missing)}); "
                "or render a .gif"
            )
    parent = Path(path).parent
    if not parent.is_dir():
        raise ConfigError(f"cannot write {str(path)!r}: no folder {str(parent)!r}")
    return suffix


def check_size(size: int | None) -> int | None:
    if size is not None and not MIN_SIZE <= size <= MAX_SIZE:
        raise ConfigError(f"--render-size must be in [{MIN_SIZE}, {MAX_SIZE}] pixels, got {size}")
    return size


# Bytes an episode keeps per pixel of each frame until it is written: the drawn RGB frame,
# Pillow's RGB copy and its one-byte palette copy.
BYTES_PER_PIXEL = 3 + 3 + 1


def _rendered(env, env_id: str) -> np.ndarray:
    """`env.render()` as an RGB frame `[H, W, 3]` uint8; EnvFailed (one line) when the env
    raised or drew something else (None, a 1-D array)."""
    with env_call(env_id, "render"):
        frame = env.render()
    array = None if frame is None else np.asarray(frame)
    if array is None or array.ndim != 3 or array.shape[2] != 3 or min(array.shape[:2]) < 1:
        what = "None" if array is None else f"an array of shape {array.shape}"
        raise EnvFailed(f"{env_id}: its render returned {what}, not an RGB frame [H, W, 3]")
    return array.astype(np.uint8, copy=False)


def check_frames_fit(frame: np.ndarray, size: int | None, steps: int | None) -> None:
    """Refuses in one line an episode of up to `steps` frames shaped like `frame` (scaled to
    `size` pixels wide) that could not be held in memory until written."""
    from jaxppo.ppo.memory import USABLE, available_memory

    height, width = frame.shape[:2]
    if size is not None:
        height, width = max(2, round(height * size / width)), size
    if steps is None:
        raise ConfigError("--render needs an env with a time limit (max_episode_steps)")
    need = steps * height * width * BYTES_PER_PIXEL
    usable = int(USABLE * available_memory())
    if need > usable:
        raise ConfigError(
            f"--render: an episode of up to {steps:,} frames of {width}x{height} pixels needs "
            f"about {need / 2**30:.3g} GiB but {usable / 2**30:.3g} GiB is usable here; lower "
            "--render-size or the env's max_episode_steps"
        )


def check_dependencies() -> None:
    """pygame, which gymnasium's renderer draws with, or a one-line refusal."""
    # rgb_array rendering needs no display: SDL's dummy driver keeps it from looking for one
    # (and from printing about it); pygame's import banner is hidden as well.
    os.environ.setdefault("SDL_VIDEODRIVER", "dummy")
    os.environ.setdefault("SDL_AUDIODRIVER", "dummy")  # a headless machine's ALSA complains
    os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
    try:
        importlib.import_module("pygame")
    except ImportError:
        raise ConfigError(
            f"rendering needs pygame, which gymnasium draws with ({RENDER_EXTRA})"
        ) from None


def _font(size: int):
    from PIL import ImageFont

    try:
        return ImageFont.load_default(size=size)
    except (TypeError, ValueError, OSError, ImportError):  # Pillow without FreeType
        return ImageFont.load_default()


def annotate(frame: np.ndarray, label: str, size: int | None) -> np.ndarray:
    """The frame scaled to `size` pixels wide (None: as rendered), `label` drawn at its top."""
    from PIL import Image, ImageDraw

    image = Image.fromarray(np.ascontiguousarray(frame))
    if size is not None and image.width != size:
        height = max(2, round(image.height * size / image.width)) // 2 * 2  # even, for MP4
        image = image.resize((size, height), Image.Resampling.LANCZOS)
    draw = ImageDraw.Draw(image)
    text_size = max(10, image.width // 22)
    # White with a black outline: readable on a light scene and on a dark one alike.
    draw.text(
        (text_size // 2, text_size // 3),
        label,
        fill=(255, 255, 255),
        font=_font(text_size),
        stroke_width=max(1, text_size // 8),
        stroke_fill=(0, 0, 0),
    )
    return np.asarray(image)


def caption_band(width: int, lines: tuple[str, ...]) -> np.ndarray:
    """`[h, width, 3]`: `lines` on a light band (`h` even, for MP4), each line's font shrunk
    until the longest fits the width (a run folder's name is long); no lines, a blank band
    of the same height."""
    from PIL import Image, ImageDraw

    margin = max(2, width // 50)
    size = max(8, width // 30)
    # The band's height follows the width alone, so that a blank band matches a captioned one.
    height = (2 * margin + (size + size // 3) * max(1, len(lines)) + 1) // 2 * 2
    draw = ImageDraw.Draw(Image.new("RGB", (1, 1)))
    shown = [line for line in lines if line]
    while (
        size > 6
        and shown
        and max(draw.textlength(t, font=_font(size)) for t in shown) > (width - 2 * margin)
    ):
        size -= 1
    font, step = _font(size), size + size // 3
    band = Image.new("RGB", (width, height), (225, 225, 225))
    draw = ImageDraw.Draw(band)
    for i, line in enumerate(lines):
        draw.text((margin, margin + i * step), line, fill=(0, 0, 0), font=font)
    return np.asarray(band)


class Frames:
    """An episode's frames `[H, W, 3]` uint8 held zlib-compressed (a drawn scene is mostly
    one colour, so it packs to a small share of its size), each decoded when it is read, the
    caption's band then put at its foot, below the scene rather than over it: the first
    frame's band holds the caption, the others' are blank (a GIF's frames share one size)."""

    def __init__(self) -> None:
        self._packed: list[bytes] = []
        self._shape: tuple[int, ...] | None = None
        self._bands: tuple[np.ndarray, np.ndarray] | None = None

    def append(self, frame: np.ndarray) -> None:
        frame = np.ascontiguousarray(frame, np.uint8)
        if self._shape is None:
            self._shape = frame.shape
        elif frame.shape != self._shape:
            raise ValueError(f"a frame of shape {frame.shape} after {self._shape}")
        self._packed.append(zlib.compress(frame.tobytes(), 1))

    def caption(self, lines: tuple[str, ...]) -> None:
        """Puts `lines` on the first frame's band."""
        if self._shape is not None:
            width = self._shape[1]
            self._bands = (caption_band(width, lines), caption_band(width, ("",) * len(lines)))

    def __len__(self) -> int:
        return len(self._packed)

    @property
    def nbytes(self) -> int:
        """The bytes the frames take as held."""
        return sum(len(packed) for packed in self._packed)

    def __getitem__(self, i: int) -> np.ndarray:
        frame = np.frombuffer(zlib.decompress(self._packed[i]), np.uint8).reshape(self._shape)
        if self._bands is None:
            return frame
        return np.concatenate([frame, self._bands[0] if i == 0 else self._bands[1]])

    def __iter__(self):
        return (self[i] for i in range(len(self)))


def gif_durations(frames: int, fps: float) -> list[int]:
    """Per-frame durations in ms for a GIF (whose clock ticks in 1/100 s): whole centiseconds
    whose running sum stays within 5 ms of `i / fps`, so 30 fps plays as 30, 40, 30, ..."""
    ends = [round(100 * (i + 1) / fps) for i in range(frames)]
    return [10 * (end - start) for start, end in zip([0, *ends[:-1]], ends, strict=True)]


def write_gif(path: Path, frames, fps: float) -> None:
    """A looping GIF of `frames` (a sequence of `[H, W, 3]` arrays) in one palette, taken
    from a sample of them (quantizing each frame on its own costs ten times as long, and
    makes colours flicker); each frame is coded as it is read."""
    from PIL import Image

    step = max(1, len(frames) // 8)
    sample = [Image.fromarray(frames[i]) for i in range(0, len(frames), step)]
    sheet = Image.new("RGB", (sum(im.width for im in sample), max(im.height for im in sample)))
    x = 0
    for im in sample:
        sheet.paste(im, (x, 0))
        x += im.width
    palette = sheet.quantize(colors=255, method=Image.Quantize.FASTOCTREE)
    # The octree averages the background to (254, 254, 254): snap near-white back to white.
    rgb = palette.getpalette() or []
    for i in range(0, len(rgb), 3):
        if min(rgb[i : i + 3]) >= 250:
            rgb[i : i + 3] = [255, 255, 255]
    palette.putpalette(rgb)
    coded = (
        Image.fromarray(frame).quantize(palette=palette, dither=Image.Dither.NONE)
        for frame in frames
    )
    next(coded).save(
        path,
        save_all=True,
        append_images=coded,
        duration=gif_durations(len(frames), fps),
        loop=0,
        disposal=1,
    )


def write_mp4(path: Path, frames, fps: float) -> None:
    """An H.264 MP4 through imageio's ffmpeg plugin (imageio-ffmpeg ships the binary)."""
    import imageio.v2 as imageio

    with warnings.catch_warnings():
        # ffmpeg runs as a subprocess: fork + exec, which JAX warns about needlessly.
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called")
        with imageio.get_writer(path, format="FFMPEG", fps=fps, macro_block_size=2) as writer:
            for frame in frames:  # one at a time, as they are decoded
                writer.append_data(frame)


def _write(path: Path, frames, fps: float) -> None:
    try:
        (write_gif if path.suffix.lower() == ".gif" else write_mp4)(path, frames, fps)
    except OSError as e:
        raise ConfigError(f"cannot write {str(path)!r}: {e.strerror or e}") from None


def render_episode(
    config,
    policy,
    path: str | Path,
    seed: int = 0,
    size: int | None = None,
    *,
    run_name: str | None = None,
    trained_seed: int | None = None,
) -> RenderResult:
    """Plays and writes one episode of `policy` (numpy observation -> action, e.g. a
    deterministic `analysis.policy.Policy`) of a run of `config` in gymnasium's renderer, from
    `env.reset(seed=seed)`. The first frame's caption names `run_name` (the run folder's
    name), `config.env`, `trained_seed` (the seed whose policy plays) and `seed`."""
    path = Path(path)
    check_renderable(config.env)
    check_output(path)
    check_size(size)
    check_dependencies()
    env = make_gymnasium(config.env, config.env_kwargs, render_mode="rgb_array")
    try:
        if "rgb_array" not in env.metadata.get("render_modes", ()):
            raise ConfigError(f"{config.env} does not render rgb_array frames; nothing to draw")
        fps = env.metadata.get("render_fps") or DEFAULT_FPS
        limit = env.spec.max_episode_steps if env.spec is not None else None
        with env_call(config.env, "reset"):
            obs, info = env.reset(seed=seed)
        first = _rendered(env, config.env)
        check_frames_fit(first, size, limit)
        frames, labels = Frames(), []
        total, step, done = 0.0, 0, False
        # A policy trained under masks plays under the env's (a recurrent one starts afresh).
        masked = getattr(policy, "masked", False)
        getattr(policy, "reset", lambda: None)()
        while not done:
            action = policy(obs, info["action_mask"]) if masked else policy(obs)
            with env_call(config.env, "step"):
                obs, reward, terminated, truncated, info = env.step(action)
                total += float(reward)
            step += 1
            done = bool(terminated or truncated)
            label = f"step {step}" + (f"/{limit}" if limit else "") + f"   return {total:.1f}"
            labels.append(label)
            frame = _rendered(env, config.env)
            if frame.shape != first.shape:  # one episode, one picture size
                raise EnvFailed(
                    f"{config.env}: its render returned a frame of shape {frame.shape} after "
                    f"one of {first.shape}"
                )
            frames.append(annotate(frame, label, size))
    finally:
        env.close()
    caption = caption_lines(config.env, seed, run_name, trained_seed)
    frames.caption(caption)
    _write(path, frames, fps)
    return RenderResult(path, len(frames), float(fps), total, tuple(labels), caption)
