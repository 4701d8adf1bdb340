"""Off-screen clips of stored segments: restore each stored step's simulator state, render, encode.

No re-simulation: a segment's frames come from its stored qpos/qvel/mocap state, so
a clip shows exactly the behaviour the label will be about.

- Backend: MUJOCO_GL must be chosen before mujoco (or metaworld) is first imported, so
  `configure_gl()` runs at the top of every function here that imports them. EGL by default (the
  GPU where there is one, Mesa's llvmpipe otherwise), OSMesa as an option; `choose_backend()` probes
  in a subprocess and names the missing Debian packages when neither works.
- Speed: multisampling off and shadows/reflections off (10 fps -> ~90 fps at 256 px on CPU).
- One renderer per process (`SegmentRenderer`); `render_clips` fans a batch's clips out to one
  spawned process per core.
- Encoding: H.264 yuv420p with +faststart (plays in every browser, starts before it has fully
  loaded), or VP9 webm, through FFmpeg's libraries (PyAV) in a thread beside the renderer, each
  frame as soon as it is rendered (`ClipWriter`). An ffmpeg subprocess fed through a pipe took
  twice the CPU (0.30 against 0.16 s for a 64-frame 256 px clip).
"""

from __future__ import annotations

import atexit
import ctypes
import logging
import multiprocessing as mp
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from dataclasses import asdict, dataclass
from fractions import Fraction
from pathlib import Path
from typing import Any, Optional

import numpy as np

from trainer.sim.envs import METAWORLD_TASKS, SimState, make_env

log = logging.getLogger(__name__)

BACKENDS = ("egl", "osmesa")
DEBIAN_PACKAGES = {"egl": "libegl1 libopengl0 libegl-mesa0 libgl1-mesa-dri", "osmesa": "libosmesa6"}
FORMATS = {"mp4": "video/mp4", "webm": "video/webm"}
# MetaWorld's corner cameras look at the table from above and come out rotated by 180 degrees.
FLIPPED_CAMERAS = ("corner", "corner2", "corner3", "corner4")
STATE_KEYS = ("qpos", "qvel", "mocap_pos", "mocap_quat")


class RenderBackendError(RuntimeError):
    """No off-screen OpenGL backend works on this machine."""


@dataclass(frozen=True)
class ClipSpec:
    """How a clip looks; part of a clip's identity in the store."""

    camera: str = "default"  # "default": corner for MetaWorld, the tracking camera for locomotion
    size: int = 256  # width = height in pixels
    fps: float = 20.0  # playback rate; 64 steps at MetaWorld's 80 Hz control are 0.8 s of sim time
    fmt: str = "mp4"  # mp4 (H.264) | webm (VP9)

    def __post_init__(self) -> None:
        if self.fmt not in FORMATS:
            raise ValueError(f"unknown clip format {self.fmt!r}; expected one of {', '.join(FORMATS)}")
        if not 16 <= self.size <= 2048 or self.size % 16:
            raise ValueError(f"clip size must be a multiple of 16 in [16, 2048], got {self.size}")
        if not 1 <= self.fps <= 240:
            raise ValueError(f"clip fps must be in [1, 240], got {self.fps}")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


# --- backend -----------------------------------------------------------------------------------

def configure_gl(backend: Optional[str] = None) -> str:
    """Set MUJOCO_GL (and PyOpenGL's platform) before mujoco is imported; returns the backend."""
    backend = (backend or os.environ.get("MUJOCO_GL") or "egl").lower()
    if backend not in BACKENDS:
        raise RenderBackendError(f"MUJOCO_GL={backend!r} is not supported; use one of {', '.join(BACKENDS)}")
    if "mujoco" in sys.modules and os.environ.get("MUJOCO_GL", "").lower() != backend:
        raise RenderBackendError(
            f"mujoco was imported with MUJOCO_GL={os.environ.get('MUJOCO_GL')!r}; cannot switch to "
            f"{backend!r} in the same process")
    os.environ["MUJOCO_GL"] = backend
    os.environ["PYOPENGL_PLATFORM"] = backend
    return backend


_PROBE = ("import mujoco; c = mujoco.GLContext(16, 16); c.make_current(); "
          "from OpenGL import GL; print(GL.glGetString(GL.GL_RENDERER).decode()); c.free()")


def probe_backend(backend: str, timeout: float = 60.0) -> tuple[bool, str]:
    """Whether an off-screen context opens with `backend` (in a fresh process); and why not."""
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        r = subprocess.run([sys.executable, "-c", _PROBE], env=env, capture_output=True, text=True,
                           timeout=timeout)
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    if r.returncode == 0:
        return True, r.stdout.strip()
    lines = [ln for ln in r.stderr.strip().splitlines() if ln.strip()]
    return False, lines[-1] if lines else f"exit status {r.returncode}"


def choose_backend(preferred: Optional[str] = None) -> str:
    """The preferred backend (MUJOCO_GL, default egl) if it works, else the other; else an error."""
    first = (preferred or os.environ.get("MUJOCO_GL") or "egl").lower()
    order = [first] + [b for b in BACKENDS if b != first]
    errors: list[tuple[str, str]] = []
    for b in order:
        ok, info = probe_backend(b)
        if ok:
            if b != first:
                log.warning("MUJOCO_GL=%s failed (%s); rendering with %s", first, errors[0][1], b)
            log.info("off-screen rendering with %s on %s", b, info)
            return b
        errors.append((b, info))
    detail = "; ".join(f"{b}: {e}" for b, e in errors)
    raise RenderBackendError(
        f"no off-screen OpenGL backend works ({detail}). Install the Debian packages "
        f"{DEBIAN_PACKAGES['egl']} (EGL) or {DEBIAN_PACKAGES['osmesa']} (OSMesa), e.g. "
        f"`sudo apt-get install {DEBIAN_PACKAGES['egl']} {DEBIAN_PACKAGES['osmesa']}`")


# --- rendering ---------------------------------------------------------------------------------

def resolve_camera(task: str, camera: str) -> str:
    if camera == "default":  # the locomotion models' `track` camera follows the body
        return "corner" if task in METAWORLD_TASKS else "track"
    return camera


def camera_id(model: Any, task: str, camera: str) -> int:
    """The model's id of a named camera (-1 for MuJoCo's free camera); a ValueError naming the
    task's cameras when it has no such camera."""
    import mujoco  # after configure_gl() (the module docstring)

    if camera == "free":
        return -1
    cam_id = int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera))
    if cam_id < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
        raise ValueError(f"task {task} has no camera {camera!r}; cameras: {', '.join(names)}, free")
    return cam_id


def check_camera(task: str, camera: str) -> None:
    """Fail before anything is queued when `camera` is not one of the task's (no rendering)."""
    configure_gl()
    env = make_env(task, seed=0)
    try:
        camera_id(env.model, task, resolve_camera(task, camera))
    finally:
        env.close()


class SegmentRenderer:
    """One environment and one off-screen context, reused for every segment of one task."""

    def __init__(self, task: str, spec: ClipSpec = ClipSpec()):
        configure_gl()
        try:
            import mujoco
        except Exception as e:  # an unusable backend fails at import on some systems
            raise RenderBackendError(_backend_hint(e)) from e

        self.task, self.spec = task, spec
        self.env = make_env(task, seed=0)
        model = self.env.model
        # Fast settings: no multisampling, no shadows or reflections.
        model.vis.quality.offsamples = 0
        model.vis.global_.offwidth = max(model.vis.global_.offwidth, spec.size)
        model.vis.global_.offheight = max(model.vis.global_.offheight, spec.size)
        try:
            self.renderer = mujoco.Renderer(model, height=spec.size, width=spec.size)
        except Exception as e:
            raise RenderBackendError(_backend_hint(e)) from e
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        self.renderer.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        camera = resolve_camera(task, spec.camera)
        self.camera: Any = camera_id(model, task, camera)
        self.flip = camera in FLIPPED_CAMERAS
        # Free the GL context before interpreter teardown unloads EGL (else noisy errors at exit).
        atexit.register(self.close)

    def frame(self) -> np.ndarray:
        """The current simulator state as an upright (H, W, 3) uint8 image."""
        self.renderer.update_scene(self.env.data, camera=self.camera)
        img = self.renderer.render()
        return np.ascontiguousarray(img[::-1, ::-1]) if self.flip else img.copy()

    def iter_frames(self, layout: np.ndarray, states: dict[str, np.ndarray]) -> Iterator[np.ndarray]:
        """One segment's (H, W, 3) uint8 frames, one by one, from its layout and (T, ...) stored
        states."""
        self.env.set_layout(layout)
        for t in range(len(states["qpos"])):
            self.env.restore(SimState(*(states[k][t] for k in STATE_KEYS)))
            yield self.frame()

    def frames(self, layout: np.ndarray, states: dict[str, np.ndarray]) -> np.ndarray:
        """(T, H, W, 3) uint8 frames of one segment from its layout and (T, ...) stored states."""
        out = np.empty((len(states["qpos"]), self.spec.size, self.spec.size, 3), np.uint8)
        for t, f in enumerate(self.iter_frames(layout, states)):
            out[t] = f
        return out

    def close(self) -> None:
        atexit.unregister(self.close)
        self.renderer.close()
        self.env.close()


def _backend_hint(e: Exception) -> str:
    b = os.environ.get("MUJOCO_GL", "egl")
    return (f"cannot open an off-screen OpenGL context with MUJOCO_GL={b}: {e}. "
            f"EGL needs the Debian packages {DEBIAN_PACKAGES['egl']}; OSMesa (MUJOCO_GL=osmesa) "
            f"needs {DEBIAN_PACKAGES['osmesa']}")


# Codec and options per format. One encoder thread: a clip is 64 small frames and every core
# already renders its own clip, so x264's threads only added synchronisation.
CODECS = {
    "mp4": ("libx264", {"preset": "veryfast", "crf": "23"}),
    "webm": ("libvpx-vp9", {"deadline": "realtime", "cpu-used": "8", "b": "0", "crf": "33"}),
}


class ClipWriter:
    """A browser-playable video written frame by frame and moved into place only when it is
    complete (`close`); a failed or abandoned clip leaves no file behind.

    The frames are encoded in a thread of this process while the caller renders the next ones
    (FFmpeg's libraries let go of the GIL), so a clip is done soon after its last frame is
    rendered, without a second pass over its frames.
    """

    _END, _CANCEL = object(), object()

    def __init__(self, path: Path, fps: float, fmt: str, size: tuple[int, int]):
        if fmt not in CODECS:
            raise ValueError(f"unknown clip format {fmt!r}; expected one of {', '.join(FORMATS)}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.stem}.{os.getpid()}.part.{fmt}")
        self.fps, self.fmt, self.size = fps, fmt, size
        self.frames: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self.error: Optional[Exception] = None
        self.thread = threading.Thread(target=self._encode, name=f"encode {self.path.name}", daemon=True)
        self.thread.start()

    def _encode(self) -> None:
        import av  # FFmpeg's libraries, with libx264 and libvpx

        codec, options = CODECS[self.fmt]
        try:
            with av.open(str(self.tmp), "w", format=self.fmt,
                         options={"movflags": "+faststart"} if self.fmt == "mp4" else {}) as container:
                stream = container.add_stream(codec, rate=Fraction(self.fps).limit_denominator(1000),
                                              options=options)
                if not isinstance(stream, av.VideoStream):
                    raise TypeError(f"codec {codec} gives a {type(stream).__name__}, not a video stream")
                stream.height, stream.width = self.size
                stream.pix_fmt = "yuv420p"
                stream.codec_context.thread_count = 1
                while (frame := self.frames.get()) is not self._END:
                    if frame is self._CANCEL:
                        return
                    for packet in stream.encode(av.VideoFrame.from_ndarray(frame, format="rgb24")):
                        container.mux(packet)
                for packet in stream.encode():
                    container.mux(packet)
        except Exception as e:  # noqa: BLE001 - raised in the caller's thread by write() or close()
            self.error = e

    def write(self, frame: np.ndarray) -> None:
        """Queue one (H, W, 3) uint8 frame; the array must not change afterwards."""
        if self.error is not None:
            raise self.error
        self.frames.put(frame)

    def close(self) -> int:
        """Encode what is queued, close and move the clip into place; returns its size in bytes."""
        self.frames.put(self._END)
        self.thread.join()
        try:
            if self.error is not None:
                raise self.error
            os.replace(self.tmp, self.path)
        finally:
            self.tmp.unlink(missing_ok=True)
        return self.path.stat().st_size

    def abandon(self) -> None:
        """Stop encoding and leave no file."""
        self.frames.put(self._CANCEL)
        self.thread.join()
        self.tmp.unlink(missing_ok=True)


# --- a batch of clips on all cores -------------------------------------------------------------

@dataclass
class ClipTask:
    """One clip to make: where it goes and the stored segment it shows."""

    clip_id: int
    path: Path
    layout: np.ndarray
    states: dict[str, np.ndarray]  # STATE_KEYS -> (T, ...)


@dataclass
class ClipResult:
    clip_id: int
    ok: bool
    frames: int = 0
    bytes: int = 0
    seconds: float = 0.0
    error: Optional[str] = None
    pid: int = 0  # the process that rendered it


_renderer: Optional[SegmentRenderer] = None


def _renderer_for(task: str, spec: ClipSpec) -> SegmentRenderer:
    global _renderer
    if _renderer is None or _renderer.task != task or _renderer.spec != spec:
        if _renderer is not None:
            _renderer.close()
        _renderer = SegmentRenderer(task, spec)
    return _renderer


def render_one(task: str, spec: ClipSpec, job: ClipTask) -> ClipResult:
    """Render and encode one clip; any failure is returned, not raised, so others go on."""
    t0 = time.perf_counter()
    try:
        renderer = _renderer_for(task, spec)
        writer = ClipWriter(job.path, spec.fps, spec.fmt, (spec.size, spec.size))
        frames = 0
        try:
            for f in renderer.iter_frames(job.layout, job.states):
                writer.write(f)
                frames += 1
        except BaseException:
            writer.abandon()
            raise
        size = writer.close()
    except RenderBackendError:
        raise  # the whole machine is unfit; no point in trying the next clip
    except Exception as e:
        log.exception("clip %s failed", job.clip_id)
        return ClipResult(job.clip_id, False, seconds=time.perf_counter() - t0,
                          error=f"{type(e).__name__}: {e}", pid=os.getpid())
    return ClipResult(job.clip_id, True, frames, size, time.perf_counter() - t0, pid=os.getpid())


_PR_SET_PDEATHSIG = 1


def die_with_parent(parent: int) -> None:
    """Have the kernel kill this process when its parent dies (Linux's parent-death signal), so a
    renderer never outlives a killed `paws worker`, writing clips the store never records."""
    if sys.platform.startswith("linux"):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the signal was asked for
        os._exit(1)


def _init_child(backend: str, parent: int) -> None:
    die_with_parent(parent)
    configure_gl(backend)


_POOL: Optional[tuple[tuple[str, int], ProcessPoolExecutor]] = None


def _pool(backend: str, workers: int) -> ProcessPoolExecutor:
    """This process's render processes, started once and kept for the next batch. Each keeps its
    renderer and GL context (`_renderer_for`), so a new batch's first clips start at once: the
    processes' start was 5.6 s of the 8.5 s from a new batch to its first pair (measured with a
    worker running, `python -m bench.bench_render --first-pair`)."""
    global _POOL
    if _POOL is not None and _POOL[0] == (backend, workers):
        return _POOL[1]
    close_pool()
    # spawn, not fork: an EGL/OSMesa context must not be inherited half-made from the parent.
    pool = ProcessPoolExecutor(workers, mp_context=mp.get_context("spawn"), initializer=_init_child,
                               initargs=(backend, os.getpid()))
    _POOL = ((backend, workers), pool)
    return pool


def close_pool() -> None:
    """Stop the kept render processes (they also die with this process)."""
    global _POOL
    if _POOL is not None:
        _POOL[1].shutdown(wait=True, cancel_futures=True)
        _POOL = None


atexit.register(close_pool)


def render_clips(task: str, spec: ClipSpec, jobs: Iterable[ClipTask], workers: Optional[int] = None,
                 on_result: Optional[Callable[[ClipResult], None]] = None,
                 should_stop: Optional[Callable[[], bool]] = None) -> list[ClipResult]:
    """Render clips on `workers` processes (default: all cores), each with its own renderer; the
    processes are kept for the next call (`_pool`).

    `on_result` sees each result as it comes (progress, store updates); `should_stop` is polled
    between clips and stops handing out new ones.
    """
    jobs = list(jobs)
    workers = max(1, min(workers or os.cpu_count() or 1, len(jobs) or 1))
    results: list[ClipResult] = []

    def _done(r: ClipResult) -> None:
        results.append(r)
        if on_result is not None:
            on_result(r)

    if workers == 1:
        configure_gl()
        for job in jobs:
            if should_stop is not None and should_stop():
                break
            _done(render_one(task, spec, job))
        return results

    pool = _pool(configure_gl(), workers)
    pending = iter(jobs)
    running = {}
    try:
        # Keep only about two clips per process in flight, so that a stop request is honoured
        # quickly and clips finish roughly in the order given (first pairs first).
        for job in pending:
            running[pool.submit(render_one, task, spec, job)] = job
            if len(running) >= 2 * workers:
                break
        while running:
            fut = next(as_completed(running))
            running.pop(fut)
            if fut.cancelled():
                continue
            _done(fut.result())
            if should_stop is not None and should_stop():
                for f in running:
                    f.cancel()
                continue
            nxt = next(pending, None)
            if nxt is not None:
                running[pool.submit(render_one, task, spec, nxt)] = nxt
    except BaseException as e:
        for f in running:
            f.cancel()
        if isinstance(e, BrokenProcessPool):  # a render process died: start afresh next time
            close_pool()
        raise
    return results
