"""Rollout videos: viewing-size frames from each environment, encoded to mp4 with PyAV.

Frames come from a :class:`VideoFrames` wrapper around each environment. MuJoCo tasks get a
renderer of their own at the viewing size (the policy's renderer and its images are untouched);
other tasks (PushT) use ``render()``. Rendering reads the simulation state and draws no random
numbers, so a recorded evaluation has the same per-episode outcomes as an unrecorded one.

Which episodes are kept (``first``, ``failures``, ``successes``) is decided by episode index, not
by the order episodes finish in, so the same videos come out whatever the number of workers.
Episodes whose outcome decides whether they are kept are encoded while they run and deleted at
the end if they are not needed: nothing buffers a whole episode in memory.
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Iterable
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path

import gymnasium as gym
import numpy as np

from vita_bench.envs import get_task, make_env, make_expert
from vita_bench.errors import UsageError
from vita_bench.fileio import current_umask

VIDEO_SELECTIONS = ("first", "failures", "successes")


@dataclass(frozen=True)
class VideoView:
    """What a task's videos show: cameras tiled left to right, each ``size`` (height, width).
    No cameras: the environment's own ``render()`` frame."""

    cameras: tuple[str, ...] = ()
    size: tuple[int, int] = (256, 256)


VIEWS: dict[str, VideoView] = {
    "pusht": VideoView(),  # render(): 256x256 with the commanded target marked
    "robomimic": VideoView(("agentview",), (256, 256)),
    "closebox": VideoView(("head_cam",), (256, 256)),
    "av_aloha": VideoView(("zed_cam_left", "zed_cam_right"), (240, 320)),  # the stereo pair, side by side
}


def view_of(task: str) -> VideoView:
    return VIEWS.get(get_task(task).family, VideoView())


@dataclass(frozen=True)
class VideoRequest:
    """``count`` episodes' videos: the first ones, or the first failures or successes (by episode index)."""

    count: int
    selection: str = "first"

    def validate(self) -> VideoRequest:
        if self.count < 1:
            raise UsageError(f"--videos must be at least 1, got {self.count}")
        if self.selection not in VIDEO_SELECTIONS:
            raise UsageError(f"unknown --videos-of {self.selection!r}; valid: {', '.join(VIDEO_SELECTIONS)}")
        return self

    def may_keep(self, episode: int) -> bool:
        """Whether ``episode`` can be among the kept videos before its outcome is known."""
        return episode < self.count if self.selection == "first" else True

    def kept(self, outcomes: dict[int, bool]) -> list[int]:
        """The episodes (indices) whose videos are kept, given each recorded episode's success."""
        wanted = {"first": lambda ok: True, "failures": lambda ok: not ok, "successes": lambda ok: ok}[self.selection]
        return sorted(ep for ep, ok in outcomes.items() if wanted(ok))[: self.count]


class VideoFrames(gym.Wrapper):
    """Adds ``video_frame()``: the task's :class:`VideoView` now, or ``None`` while ``recording`` is off."""

    def __init__(self, env: gym.Env, view: VideoView):
        super().__init__(env)
        self.view = view
        self.recording = False
        self._renderer = None
        self._scene_option = None

    def video_frame(self) -> np.ndarray | None:
        if not self.recording:
            return None
        if not self.view.cameras:
            return np.asarray(self.env.render())
        return np.concatenate([self._render(camera) for camera in self.view.cameras], axis=1)

    def _render(self, camera: str) -> np.ndarray:
        base = self.env.unwrapped
        if self._renderer is None:
            from vita_bench.envs.mujoco_render import fast_renderer

            h, w = self.view.size
            self._renderer, self._scene_option = fast_renderer(
                base._camera_model, h, w, hide_groups=getattr(base, "hidden_geom_groups", ()))
        self._renderer.update_scene(base._camera_data, camera=camera, scene_option=self._scene_option)
        return self._renderer.render().copy()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        super().close()


def make_video_env(task: str, render_pixels: bool, **kwargs) -> VideoFrames:
    """``make_env`` with :class:`VideoFrames` outermost (``render_mode`` only feeds ``render()``)."""
    return VideoFrames(make_env(task, render_pixels=render_pixels, render_mode="rgb_array", **kwargs), view_of(task))


@functools.cache
def _font():
    from PIL import ImageFont

    return ImageFont.load_default()


def stamp(frame: np.ndarray, text: str) -> np.ndarray:
    """``frame`` with ``text`` in the top-left corner, white on black (drawn on that corner only: fast)."""
    from PIL import Image, ImageDraw

    font = _font()
    left, top, right, bottom = font.getbbox(text)
    h, w = min(frame.shape[0], bottom + 6), min(frame.shape[1], right + 8)
    label = Image.new("RGB", (w, h))
    ImageDraw.Draw(label).text((4, 3), text, fill=(255, 255, 255), font=font)
    out = frame.copy()
    out[:h, :w] = np.asarray(label)
    return out


class Mp4Writer:
    """H.264 mp4 frames of one size (yuv420p: odd sizes are padded by a pixel)."""

    def __init__(self, path: str | Path, fps: float):
        import av

        self.path = Path(path)
        self._container = av.open(str(self.path), mode="w")
        self._stream = self._container.add_stream("libx264", rate=Fraction(fps).limit_denominator(1000))
        self._stream.pix_fmt = "yuv420p"
        self._stream.options = {"crf": "23", "preset": "veryfast"}
        self.frames = 0

    def write(self, frame: np.ndarray) -> None:
        import av

        h, w = frame.shape[:2]
        if h % 2 or w % 2:
            frame = np.pad(frame, ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
        if self.frames == 0:
            self._stream.height, self._stream.width = frame.shape[:2]
        for packet in self._stream.encode(av.VideoFrame.from_ndarray(np.ascontiguousarray(frame), format="rgb24")):
            self._container.mux(packet)
        self.frames += 1

    def close(self) -> None:
        for packet in self._stream.encode():
            self._container.mux(packet)
        self._container.close()


COMPRESSION = 10
"""How many times smaller than raw YUV 4:2:0 an H.264 frame (crf 23) is assumed to be, at the
least: rendered scenes compress 50-100 times, so the estimate below errs on the large side."""


def video_bytes_estimate(task: str, request: VideoRequest, envs: int = 1) -> int:
    """The disk the videos of ``request`` may take at once, estimated before any rollout: every
    kept video at the task's episode step limit, plus (when outcomes decide) one in flight per env."""
    view = view_of(task)
    h, w = view.size
    width = w * max(1, len(view.cameras))
    frames = get_task(task).max_episode_steps + 1
    videos = request.count + (0 if request.selection == "first" else max(1, envs))
    return int(videos * frames * h * width * 1.5 / COMPRESSION)


def check_video_space(task: str, request: VideoRequest, directory: str | Path, envs: int = 1) -> None:
    """Refuse, in one line and before the rollouts, videos that would not fit in ``directory``'s disk."""
    import shutil

    need = video_bytes_estimate(task, request, envs)
    directory = Path(directory)
    while not directory.exists() and directory != directory.parent:  # the nearest existing ancestor
        directory = directory.parent
    free = shutil.disk_usage(directory).free
    if free < need:
        raise UsageError(f"--videos {request.count} of {task} may need about {need / 2**20:.0f} MiB and "
                         f"{directory} has {free / 2**20:.0f} MiB free: free some space or ask for fewer videos")


def video_name(episode: int, seed: int, success: bool, length: int) -> str:
    return f"episode{episode:03d}_seed{seed}_{'success' if success else 'failure'}_{length}steps.mp4"


class EpisodeVideos:
    """Records episodes into ``directory`` and keeps the ones ``request`` selects.

    One episode: :meth:`start`, :meth:`add` per frame, :meth:`end`. A
    :func:`~vita_bench.evaluation.rollout.run_episodes` call drives it through :meth:`started`
    (after each reset), :meth:`stepped` (after each step) and :meth:`end`. :meth:`finish` returns the
    kept videos.
    """

    make_env = staticmethod(make_video_env)
    """The environment factory ``run_episodes`` uses while recording."""

    def __init__(self, task: str, request: VideoRequest, directory: str | Path):
        self.request = request.validate()
        self.fps = get_task(task).fps
        self.directory = Path(directory)
        self.directory.mkdir(parents=True, exist_ok=True)
        self._writers: dict[int, Mp4Writer] = {}
        self._seeds: dict[int, int] = {}
        self._outcomes: dict[int, bool] = {}
        self._names: dict[int, str] = {}

    # -- one episode -----------------------------------------------------------------------------
    def wants(self, episode: int) -> bool:
        """Whether ``episode`` may end up kept (lower episodes do not already fill the request)."""
        kept = self.request.kept(self._outcomes)
        filled = len(kept) == self.request.count and max(kept) < episode
        return self.request.may_keep(episode) and not filled

    def start(self, episode: int, seed: int) -> None:
        handle, path = tempfile.mkstemp(prefix=f".episode{episode:03d}.", suffix=".mp4", dir=self.directory)
        os.close(handle)
        self._writers[episode] = Mp4Writer(path, self.fps)
        self._seeds[episode] = seed

    def recording(self, episode: int | None) -> bool:
        return episode in self._writers

    def add(self, episode: int, frame: np.ndarray) -> None:
        writer = self._writers[episode]
        writer.write(stamp(frame, f"seed {self._seeds[episode]}  step {writer.frames}"))

    def end(self, episode: int, success: bool, length: int) -> None:
        writer = self._writers.pop(episode, None)
        if writer is None:
            return
        writer.close()
        self._outcomes[episode] = success
        name = video_name(episode, self._seeds[episode], success, length)
        os.chmod(writer.path, 0o666 & ~current_umask())  # as open() would make it (mkstemp makes 0600)
        os.replace(writer.path, self.directory / name)
        self._names[episode] = name
        self._prune()

    def _prune(self) -> None:
        """Delete the finished videos that cannot be kept any more (unwanted outcome, or surplus)."""
        kept = set(self.request.kept(self._outcomes))
        for ep in [e for e in self._names if e not in kept]:
            (self.directory / self._names.pop(ep)).unlink(missing_ok=True)

    def finish(self) -> list[Path]:
        """The kept videos, in episode order; unfinished recordings are removed."""
        for writer in self._writers.values():  # an interrupted rollout
            writer.close()
            writer.path.unlink(missing_ok=True)
        self._writers.clear()
        self._prune()
        return [self.directory / self._names[ep] for ep in sorted(self._names)]

    # -- a vector env's slots (run_episodes) -----------------------------------------------------
    def started(self, envs, slot_episode: list[int | None], slots: list[int], seeds: list[int]) -> None:
        """``slots`` were just reset to the episodes ``slot_episode`` names (``None``: idle)."""
        for i in slots:
            if slot_episode[i] is not None and self.wants(slot_episode[i]):
                self.start(slot_episode[i], seeds[slot_episode[i]])
        envs.set_attr("recording", [self.recording(ep) for ep in slot_episode])
        self._add_frames(envs, slot_episode, slots)

    def stepped(self, envs, slot_episode: list[int | None]) -> None:
        self._add_frames(envs, slot_episode, range(envs.num_envs))

    def _add_frames(self, envs, slot_episode: list[int | None], slots) -> None:
        frames = envs.call("video_frame")
        for i in slots:
            if self.recording(slot_episode[i]):
                self.add(slot_episode[i], frames[i])


def expert_videos(task: str, seeds: Iterable[int], videos) -> list[Path]:
    """Videos of the expert on ``seeds`` (attempt ``k`` is episode ``k``), recorded by ``videos``
    (an :class:`EpisodeVideos`). Each episode is a function of its seed,
    so these are the episodes the store was made of."""
    from vita_bench.datasets.demos import record_episode

    env = make_video_env(task, render_pixels=False)
    env.recording = True
    expert = make_expert(task, env)
    try:
        for k, seed in enumerate(seeds):
            if videos.wants(k):
                videos.start(k, seed)
                episode, success = record_episode(env, expert, seed, None,
                                                  on_frame=lambda k=k: videos.add(k, env.video_frame()))
                videos.end(k, success, len(episode["action"]))
    finally:
        env.close()
    return videos.finish()
