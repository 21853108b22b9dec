"""Headless pictures of the humanoid: frames of a qpos sequence, a snapshot strip like the
paper's Figs. 7 and 9, and a GIF (`humanoid.md`; the trajectories come from
:mod:`dcob_jax.humanoid.replay`).

Rendering uses MuJoCo's own OpenGL renderer (``mjr_render``) offscreen. The GL backend is chosen
when a renderer is created, from ``MUJOCO_GL`` (``egl``, ``osmesa``, ``glfw``; unset: ``egl``
without a ``DISPLAY``, else ``glfw``), not when ``mujoco`` was imported, so a process that
imported MuJoCo before setting the variable still renders. Where no backend works,
:class:`RenderUnavailable` says why.

The picture model is the robot's own MJCF (:func:`dcob_jax.humanoid.model.model_xml`) with a
light, a checkered floor (5-cm squares, so the distance covered is readable) and link colours
added; bodies and joints are untouched, so any qpos of the simulation models renders as is.
"""

from __future__ import annotations

import os
from typing import NamedTuple

import mujoco
import numpy as np

from dcob_jax.humanoid import model as hm

_VISUAL = """  <visual>
    <global offwidth="{w}" offheight="{h}"/>
    <quality shadowsize="2048" offsamples="4"/>
    <headlight ambient="0.45 0.45 0.45" diffuse="0.45 0.45 0.45" specular="0.05 0.05 0.05"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="1 1 1" rgb2="0.86 0.89 0.93"
             width="64" height="64"/>
    <texture name="checker" type="2d" builtin="checker" rgb1="0.86 0.86 0.84"
             rgb2="0.70 0.70 0.68" width="256" height="256"/>
    <material name="floor" texture="checker" texrepeat="10 10" texuniform="true"/>
  </asset>
"""
_LIGHT = ('    <light name="sun" directional="true" pos="0 -1 2" dir="0.2 0.6 -1" '
          'diffuse="0.6 0.6 0.6" castshadow="true"/>\n')

# link colours (RGBA) by body: torso and head, arms, legs, feet
_COLOURS = {
    "L0_torso": (0.22, 0.33, 0.58, 1), "L1_head": (0.86, 0.62, 0.25, 1),
    "arm": (0.62, 0.66, 0.74, 1), "leg": (0.52, 0.56, 0.66, 1), "foot": (0.25, 0.25, 0.28, 1),
}


class RenderUnavailable(RuntimeError):
    """No OpenGL backend could create an offscreen context (the message says which and why)."""


def render_model(max_width: int = 1280, max_height: int = 960) -> mujoco.MjModel:
    """The robot for pictures: the simulation MJCF plus light, floor texture and colours."""
    xml = hm.model_xml("all")
    floor = f'<geom name="{hm.FLOOR_GEOM}"'
    if floor not in xml:
        raise ValueError(f"humanoid.xml: no geom named {hm.FLOOR_GEOM!r}")
    xml = xml.replace(floor, floor + ' material="floor"', 1)
    xml = xml.replace("  <worldbody>", _VISUAL.format(w=max_width, h=max_height)
                      + "  <worldbody>\n" + _LIGHT, 1)
    m = mujoco.MjModel.from_xml_string(xml)
    for g in range(m.ngeom):
        if m.geom_bodyid[g] == 0:  # the floor keeps its material
            continue
        body = mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, int(m.geom_bodyid[g])) or ""
        if body in _COLOURS:
            m.geom_rgba[g] = _COLOURS[body]
        elif body.endswith("_foot"):
            m.geom_rgba[g] = _COLOURS["foot"]
        elif any(p in body for p in ("shoulder", "arm")):
            m.geom_rgba[g] = _COLOURS["arm"]
        elif body:
            m.geom_rgba[g] = _COLOURS["leg"]
    return m


class SideCamera(NamedTuple):
    """A camera beside the robot, looking along +y, so the forward direction +x runs to the
    right of the picture (the paper's side views).

    follow: 'x' — the view slides with the torso along x at a fixed height (the floor stays
    put in the picture, so a jump's height shows); 'xy' — along x and y; 'none' — fixed at
    ``lookat``. distance (m), azimuth and elevation (degrees) as MuJoCo's free camera.
    """

    distance: float = 0.6
    azimuth: float = 90.0
    elevation: float = -10.0
    lookat: tuple[float, float, float] = (0.0, 0.0, 0.13)
    follow: str = "x"


def _gl_context(width: int, height: int):
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if not backend:
        backend = "glfw" if os.environ.get("DISPLAY") else "egl"
    try:
        if backend == "egl":
            from mujoco.egl import GLContext
        elif backend == "osmesa":
            from mujoco.osmesa import GLContext
        elif backend in ("glfw", "glx", "1", "on", "true", "enable", "enabled"):
            from mujoco.glfw import GLContext
        else:
            raise RenderUnavailable(f"MUJOCO_GL={backend!r}: rendering is disabled or unknown "
                                    f"(use egl, osmesa or glfw)")
        ctx = GLContext(width, height)
        ctx.make_current()
        return ctx
    except RenderUnavailable:
        raise
    except Exception as err:  # ImportError, RuntimeError, EGL/OSMesa errors
        raise RenderUnavailable(f"no OpenGL context with MUJOCO_GL={backend!r}: "
                                f"{type(err).__name__}: {err}") from None


class Offscreen:
    """One offscreen renderer of a model at width × height (close it, or use ``with``)."""

    def __init__(self, m: mujoco.MjModel, width: int, height: int):
        if width > m.vis.global_.offwidth or height > m.vis.global_.offheight:
            raise ValueError(f"width, height: {width}×{height} exceeds the model's offscreen "
                             f"buffer {m.vis.global_.offwidth}×{m.vis.global_.offheight}")
        self.m, self.width, self.height = m, width, height
        self._ctx = _gl_context(width, height)
        try:
            self._con = mujoco.MjrContext(m, mujoco.mjtFontScale.mjFONTSCALE_100)
            mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        except Exception as err:
            self._ctx.free()
            raise RenderUnavailable(f"MuJoCo render context: {type(err).__name__}: {err}") from None
        self._scene = mujoco.MjvScene(m, maxgeom=1000)
        self._opt = mujoco.MjvOption()
        self._pert = mujoco.MjvPerturb()
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._rgb = np.empty((height, width, 3), np.uint8)

    def render(self, d: mujoco.MjData, cam: mujoco.MjvCamera) -> np.ndarray:
        """The picture of ``d`` (kinematics already computed) as (height, width, 3) uint8."""
        self._ctx.make_current()
        mujoco.mjv_updateScene(self.m, d, self._opt, self._pert, cam,
                               mujoco.mjtCatBit.mjCAT_ALL, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        mujoco.mjr_readPixels(self._rgb, None, self._rect, self._con)
        return np.flipud(self._rgb).copy()

    def close(self):
        if getattr(self, "_con", None) is not None:
            self._con.free()
            self._con = None
        if getattr(self, "_ctx", None) is not None:
            self._ctx.free()
            self._ctx = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def camera_lookat(camera: SideCamera, torso_xyz) -> np.ndarray:
    """The camera's look-at point for a torso position (see :class:`SideCamera`)."""
    look = np.array(camera.lookat, np.float64)
    if camera.follow in ("x", "xy"):
        look[0] += torso_xyz[0]
    if camera.follow == "xy":
        look[1] += torso_xyz[1]
    return look


def render_frames(mj_model: mujoco.MjModel, qpos_seq, *, width: int = 320, height: int = 240,
                  camera: SideCamera = SideCamera()) -> np.ndarray:
    """Pictures of the robot at each qpos: (F, nq) → (F, height, width, 3) uint8.

    ``mj_model``: a model of the robot (:func:`render_model` for pictures; a simulation model
    renders too, unlit and untextured). The camera follows the torso (see :class:`SideCamera`).
    Raises :class:`RenderUnavailable` when no GL backend works.
    """
    qpos_seq = np.asarray(qpos_seq, np.float64)
    if qpos_seq.ndim != 2 or qpos_seq.shape[1] != mj_model.nq:
        raise ValueError(f"qpos_seq: shape {qpos_seq.shape}; expected (F, {mj_model.nq})")
    if camera.follow not in ("x", "xy", "none"):
        raise ValueError(f"camera.follow: {camera.follow!r}; allowed are 'x', 'xy', 'none'")
    torso = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, hm.BODY_NAMES[0])
    d = mujoco.MjData(mj_model)
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.distance, cam.azimuth, cam.elevation = camera.distance, camera.azimuth, camera.elevation
    out = np.empty((qpos_seq.shape[0], height, width, 3), np.uint8)
    with Offscreen(mj_model, width, height) as r:
        for f, q in enumerate(qpos_seq):
            d.qpos[:] = q
            mujoco.mj_kinematics(mj_model, d)
            mujoco.mj_camlight(mj_model, d)
            cam.lookat[:] = camera_lookat(camera, d.xpos[torso])
            out[f] = r.render(d, cam)
    return out


def snapshot_indices(num_frames: int, count: int = 8) -> np.ndarray:
    """``count`` evenly spaced frame indices from the first to the last (fewer if short)."""
    if num_frames < 1:
        raise ValueError("frames: empty")
    count = max(1, min(count, num_frames))
    return np.unique(np.round(np.linspace(0, num_frames - 1, count)).astype(int))


def snapshot_strip(frames, times, path, *, count: int = 8, rows: int = 1,
                   title: str | None = None, notes=None, dpi: int = 150) -> np.ndarray:
    """A PNG of ``count`` evenly spaced snapshots, numbered, with their times under each, in
    ``rows`` rows read left to right (the layout of the paper's Figs. 7 and 9).

    frames (F, H, W, 3); times (F,) in seconds; notes: optional (F,) strings added under the
    time (e.g. the torso's x, since the camera follows the robot). Returns the indices shown.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    frames = np.asarray(frames)
    times = np.asarray(times, np.float64)
    if frames.ndim != 4 or frames.shape[-1] != 3:
        raise ValueError(f"frames: shape {frames.shape}; expected (F, H, W, 3)")
    if times.shape != (frames.shape[0],):
        raise ValueError(f"times: shape {times.shape}; expected ({frames.shape[0]},)")
    if notes is not None and len(notes) != frames.shape[0]:
        raise ValueError(f"notes: {len(notes)} entries; expected {frames.shape[0]}")
    idx = snapshot_indices(frames.shape[0], count)
    rows = max(1, min(rows, len(idx)))
    cols = -(-len(idx) // rows)
    h, w = frames.shape[1:3]
    panel_w = 1.6
    label_h = 0.45 if notes is not None else 0.3
    fig_h = rows * (panel_w * h / w + label_h) + (0.3 if title else 0.05)
    fig, axes = plt.subplots(rows, cols, figsize=(panel_w * cols, fig_h), squeeze=False,
                             layout="compressed")
    for ax in axes.ravel():
        ax.axis("off")
    for n, i in enumerate(idx):
        ax = axes[n // cols, n % cols]
        ax.imshow(frames[i])
        label = f"({n + 1}) t = {times[i]:.2f} s"
        if notes is not None:
            label += f"\n{notes[i]}"
        ax.set_title(label, fontsize=7, y=0.0, pad=-3, va="top")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return idx


def write_gif(frames, path, fps: float = 20.0) -> str:
    """An endlessly looping GIF of frames (F, H, W, 3) uint8 at ``fps`` (GIF timing is in 10-ms
    units, so 20, 25 or 50 fps play exactly). Pillow only, no ffmpeg."""
    from PIL import Image

    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.shape[0] < 1:
        raise ValueError(f"frames: shape {frames.shape}; expected (F, H, W, 3), F >= 1")
    if not fps > 0:
        raise ValueError(f"fps: {fps!r}; expected > 0")
    images = [Image.fromarray(f.astype(np.uint8)) for f in frames]
    # one palette for the whole clip (taken from a mosaic of a few frames): no flicker
    pick = snapshot_indices(len(images), 6)
    mosaic = Image.fromarray(np.concatenate([frames[i] for i in pick], axis=0).astype(np.uint8))
    palette = mosaic.quantize(colors=128, method=Image.Quantize.MEDIANCUT)
    quant = [im.quantize(palette=palette, dither=Image.Dither.NONE) for im in images]
    duration = max(10, int(round(1000.0 / fps / 10.0)) * 10)
    quant[0].save(path, save_all=True, append_images=quant[1:], duration=duration, loop=0,
                  optimize=False, disposal=1)
    return os.fspath(path)


def default_camera(task: str) -> SideCamera:
    """The side view per task: the crawl close and low; the jump wider, to keep the head in
    the picture at the top of a jump."""
    if task == "jump":
        return SideCamera(distance=0.75, elevation=-6.0, lookat=(0.0, 0.0, 0.18))
    return SideCamera()
