"""Clips on CPU: restored stored states render upright, encode to playable video, and a decoded
frame matches a direct render of the same state."""

from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.render


def write_clip(writer, frames: np.ndarray) -> int:
    for f in frames:
        writer.write(f)
    return writer.close()


def decode(path) -> np.ndarray:
    """A video's frames as (T, H, W, 3) uint8 RGB, decoded by FFmpeg (PyAV)."""
    import av

    with av.open(str(path)) as c:
        return np.stack([f.to_ndarray(format="rgb24") for f in c.decode(video=0)])


@pytest.mark.slow
def test_clip_decodes_and_matches_direct_render(dataset, tmp_path):
    import mujoco

    from storage import db
    from storage.datasets import get_dataset, segment_arrays
    from trainer.sim.envs import SimState, make_env
    from trainer.sim.render import STATE_KEYS, ClipSpec, ClipWriter, SegmentRenderer

    with db.session() as s:
        ds = get_dataset(s, dataset)
    segs = segment_arrays(ds, STATE_KEYS, indices=np.array([0, 1]))
    spec = ClipSpec(size=96, fps=20)
    r = SegmentRenderer(ds.task, spec)
    frames = r.frames(segs["layout"][0], {k: segs[k][0] for k in STATE_KEYS})
    assert frames.shape == (ds.segment_len, 96, 96, 3) and frames.dtype == np.uint8
    mp4 = tmp_path / "a.mp4"
    assert write_clip(ClipWriter(mp4, spec.fps, "mp4", (96, 96)), frames) > 1000
    video = decode(mp4)
    assert video.shape == frames.shape
    assert mp4.read_bytes()[4:8] == b"ftyp"
    # +faststart: the index (moov) comes before the media data (mdat)
    head = mp4.read_bytes()
    assert head.index(b"moov") < head.index(b"mdat")
    webm = tmp_path / "a.webm"
    write_clip(ClipWriter(webm, spec.fps, "webm", (96, 96)), frames)
    assert decode(webm).shape == frames.shape

    # A direct render of step t, independent of SegmentRenderer: its own env, layout, state.
    t = 40
    env = make_env(ds.task, seed=123)
    env.set_layout(segs["layout"][0])
    env.restore(SimState(*(segs[k][0][t] for k in STATE_KEYS)))
    env.model.vis.quality.offsamples = 0
    direct_r = mujoco.Renderer(env.model, 96, 96)
    direct_r.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
    direct_r.scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
    direct_r.update_scene(env.data, camera="corner")
    direct = direct_r.render()[::-1, ::-1]  # corner cameras come out upside down
    direct_r.close()
    assert np.array_equal(frames[t], direct)  # renderer output: pixel for pixel
    err = np.abs(video[t].astype(int) - direct.astype(int)).mean()
    other = np.abs(video[t].astype(int) - frames[5].astype(int)).mean()
    assert err < 6.0, err  # lossy H.264, but the same picture ...
    assert other > err  # ... and closer to its own frame than to another step's
    r.close()


def test_bad_spec_and_camera(dataset):
    from storage import db
    from storage.datasets import get_dataset
    from trainer.sim.render import ClipSpec, SegmentRenderer

    with pytest.raises(ValueError, match="multiple of 16"):
        ClipSpec(size=100)
    with pytest.raises(ValueError, match="format"):
        ClipSpec(fmt="gif")
    with db.session() as s:
        ds = get_dataset(s, dataset)
    with pytest.raises(ValueError, match="no camera 'nope'.*corner"):
        SegmentRenderer(ds.task, ClipSpec(camera="nope", size=32))


def test_backend_probe_names_packages(monkeypatch):
    from trainer.sim import render

    monkeypatch.setattr(render, "probe_backend", lambda b, timeout=60.0: (False, f"{b} missing"))
    with pytest.raises(render.RenderBackendError, match="libegl1.*libosmesa6"):
        render.choose_backend()
    ok = {"egl": (False, "no EGL"), "osmesa": (True, "llvmpipe")}
    monkeypatch.setattr(render, "probe_backend", lambda b, timeout=60.0: ok[b])
    assert render.choose_backend("egl") == "osmesa"


def test_egl_probe_really_works_here():
    from trainer.sim.render import probe_backend

    ok, info = probe_backend("egl")
    assert ok, info


def test_a_failed_clip_is_recorded_and_others_render(dataset, tmp_path):
    from storage import db
    from storage.datasets import get_dataset, segment_arrays
    from trainer.sim.render import STATE_KEYS, ClipSpec, ClipTask, render_clips

    with db.session() as s:
        ds = get_dataset(s, dataset)
    segs = segment_arrays(ds, STATE_KEYS, indices=np.array([2, 3]))
    out = tmp_path / "clips"
    good = [ClipTask(i, out / f"{i}.mp4", segs["layout"][i], {k: segs[k][i][:8] for k in STATE_KEYS})
            for i in range(2)]
    broken = ClipTask(9, out / "9.mp4", segs["layout"][0],
                      {k: segs[k][0][:8, :2] for k in STATE_KEYS})  # truncated state vectors
    # Fails half-way, after four frames went to the encoder: qvel stops at step 4.
    half = ClipTask(7, out / "7.mp4", segs["layout"][0],
                    {k: segs[k][0][:4 if k == "qvel" else 8] for k in STATE_KEYS})
    seen = []
    results = render_clips(ds.task, ClipSpec(size=32), [good[0], broken, half, good[1]], workers=1,
                           on_result=seen.append)
    assert [r.clip_id for r in seen] == [0, 9, 7, 1]
    by_id = {r.clip_id: r for r in results}
    assert by_id[0].ok and by_id[1].ok and by_id[0].frames == 8
    assert not by_id[9].ok and by_id[9].error and not by_id[7].ok and "index" in by_id[7].error
    assert sorted(p.name for p in out.iterdir()) == ["0.mp4", "1.mp4"]  # no partial file left


@pytest.mark.slow
def test_render_processes_are_kept_for_the_next_batch(dataset, tmp_path):
    """Two calls on 2 processes: the second batch's clips are rendered by the first one's
    processes (warm renderers, no start-up), and closing the pool lets a third start afresh."""
    from storage import db
    from storage.datasets import get_dataset, segment_arrays
    from trainer.sim import render
    from trainer.sim.render import STATE_KEYS, ClipSpec, ClipTask, render_clips

    with db.session() as s:
        ds = get_dataset(s, dataset)
    segs = segment_arrays(ds, STATE_KEYS, indices=np.arange(4))

    def batch(name: str) -> list[ClipTask]:
        return [ClipTask(i, tmp_path / name / f"{i}.mp4", segs["layout"][i],
                         {k: segs[k][i][:4] for k in STATE_KEYS}) for i in range(4)]

    render.close_pool()
    try:
        first = render_clips(ds.task, ClipSpec(size=32), batch("a"), workers=2)
        second = render_clips(ds.task, ClipSpec(size=32), batch("b"), workers=2)
        assert all(r.ok for r in first + second)
        assert {r.pid for r in second} <= {r.pid for r in first}
        render.close_pool()
        third = render_clips(ds.task, ClipSpec(size=32), batch("c"), workers=2)
        assert all(r.ok for r in third) and not {r.pid for r in third} & {r.pid for r in first}
    finally:
        render.close_pool()



def test_locomotion_clip_follows_the_body():
    """A walker that moves on stays in view: the default camera for locomotion tracks its body."""
    from trainer.sim.envs import SimState, make_env
    from trainer.sim.render import ClipSpec, SegmentRenderer, resolve_camera

    assert resolve_camera("Hopper-v5", "default") == "track"
    env = make_env("HalfCheetah-v5", seed=0)
    env.reset(seed=0)
    here = env.sim_state()
    there = SimState(here.qpos.copy(), here.qvel, here.mocap_pos, here.mocap_quat)
    there.qpos[0] += 5.0  # five metres further along the track

    def camera_x(camera: str) -> list[float]:
        r = SegmentRenderer("HalfCheetah-v5", ClipSpec(size=64, camera=camera))
        xs = []
        for st in (here, there):
            r.env.restore(st)
            frame = r.frame()
            assert frame.shape == (64, 64, 3) and frame.std() > 5  # a real picture, not blank
            xs.append(float(r.renderer.scene.camera[0].pos[0]))
        r.close()
        return xs

    tracked = camera_x("default")
    assert abs((tracked[1] - tracked[0]) - 5.0) < 0.2  # the camera moved with the body
    fixed = camera_x("free")
    assert abs(fixed[1] - fixed[0]) < 1e-6
