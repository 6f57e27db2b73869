"""The head depth camera (mjcf.DEPTH_CAMERA) rendered for many worlds: MuJoCo-Warp's batched
ray tracer in a shard worker, or native MuJoCo's OpenGL renderer for one world.

Both return raw planar depth in metres, (nworld, height, width) at the camera's resolution
(RobotConfig.camera), with 0 where a ray hit nothing (mujoco_warp's miss value; native MuJoCo's
far-plane background is mapped to 0 too), so that physics.depth's one pipeline turns either into
the policy's image.
"""

from __future__ import annotations

import os

import mujoco
import numpy as np

from physics.mjcf import CAMERA_GROUPS, DEPTH_CAMERA


def camera_id(model: mujoco.MjModel) -> int:
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, DEPTH_CAMERA)
    if cam < 0:
        raise ValueError(f"the model has no camera named {DEPTH_CAMERA!r} (physics.mjcf.robot_spec adds it)")
    return cam


def resolution(model: mujoco.MjModel) -> tuple[int, int]:
    """(height, width) of the depth camera."""
    w, h = model.cam_resolution[camera_id(model)]
    return int(h), int(w)


class WarpDepth:
    """mujoco_warp's renderer over every world of one Model/Data (a shard): the scene's BVH is
    refitted to the worlds' current poses and per-world geom sizes, then one ray per pixel."""

    def __init__(self, mjw, template: mujoco.MjModel, m, d, nworld: int):
        self.mjw, self.m, self.d = mjw, m, d
        self.h, self.w = resolution(template)
        self.rc = mjw.create_render_context(
            template, nworld, cam_res=(self.w, self.h), render_rgb=False, render_depth=True,
            use_textures=False, use_shadows=False, enabled_geom_groups=list(CAMERA_GROUPS),
            cam_active=[DEPTH_CAMERA],
        )
        self.adr = int(self.rc.depth_adr.numpy()[0])

    def render(self) -> np.ndarray:
        """(nworld, h, w) float32 depth (m) at the poses of the last kinematics (the last step)."""
        self.mjw.refit_bvh(self.m, self.d, self.rc)
        self.mjw.render(self.m, self.d, self.rc)
        flat = self.rc.depth_data.numpy()[:, self.adr : self.adr + self.h * self.w]
        return flat.reshape(-1, self.h, self.w)


def use_egl() -> None:
    """Native MuJoCo renders offscreen through EGL (no display on these machines); MuJoCo reads
    MUJOCO_GL when it is first imported, so a process must set it before that: the native
    workers are spawned with it."""
    os.environ.setdefault("MUJOCO_GL", "egl")


class NativeDepth:
    """Native MuJoCo's depth rendering of one model's head camera (an OpenGL context per
    renderer; one per world model, made on first use)."""

    def __init__(self, model: mujoco.MjModel):
        self.h, self.w = resolution(model)
        self.cam = camera_id(model)
        self.renderer = mujoco.Renderer(model, self.h, self.w)
        self.renderer.enable_depth_rendering()
        self.scene_option = mujoco.MjvOption()
        self.scene_option.geomgroup[:] = 0
        self.scene_option.geomgroup[list(CAMERA_GROUPS)] = 1
        # background: OpenGL's far plane, returned as depth zfar * extent
        self.far = float(model.vis.map.zfar * model.stat.extent)

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """(h, w) float32 depth (m), 0 where nothing was hit."""
        self.renderer.update_scene(data, camera=self.cam, scene_option=self.scene_option)
        depth = self.renderer.render().astype(np.float32)
        depth[depth >= 0.999 * self.far] = 0.0
        return depth

    def close(self) -> None:
        self.renderer.close()
