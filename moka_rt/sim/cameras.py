"""Offscreen rendering of the scene's cameras: RGB, metric depth, segmentation, calibration.

Camera convention (the one used everywhere in MOKA-RT, as in OpenCV): the camera frame has x to
the right of the image, y down the image and z forward along the optical axis. ``extrinsics`` is
the 4x4 camera-to-world pose in that convention (a point ``p_cam`` maps to
``extrinsics @ [p_cam, 1]``); ``intrinsics`` is the 3x3 pinhole matrix K for pixel coordinates
whose integer values are pixel centres (``u`` = column, ``v`` = row, (0, 0) the centre of the top
left pixel). Depth is the z coordinate in that camera frame, in metres (not the ray length).

One GL context and one MuJoCo render context (the offscreen buffer) serve every image size:
smaller images render into a corner of the buffer. RGB and depth come from one render pass,
segmentation from a second pass over the same scene update. Shadows, reflections and
multisampling are off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from moka_rt.sim.errors import RenderSizeError, UnknownCameraError

# MuJoCo cameras look down their -z with y up; OpenCV's look down +z with y down.
_MUJOCO_TO_OPENCV = np.diag([1.0, -1.0, -1.0])


@dataclass(frozen=True)
class CameraImage:
    """One RGB-D frame with its calibration (OpenCV convention, see the module docstring)."""

    rgb: np.ndarray
    """uint8, H x W x 3."""
    depth: np.ndarray
    """float32 metres, H x W; pixels that see nothing hold the far clipping distance."""
    intrinsics: np.ndarray
    """3 x 3 pinhole matrix K."""
    extrinsics: np.ndarray
    """4 x 4 camera-to-world pose."""
    camera: str = ""
    time: float = 0.0
    """Simulation time (s) of the frame."""


def intrinsics_matrix(fovy_deg: float, width: int, height: int) -> np.ndarray:
    """K of a MuJoCo camera with vertical field of view ``fovy_deg`` (square pixels)."""
    focal = 0.5 * height / math.tan(math.radians(fovy_deg) / 2)
    return np.array(
        [[focal, 0.0, (width - 1) / 2], [0.0, focal, (height - 1) / 2], [0.0, 0.0, 1.0]]
    )


def extrinsics_matrix(data: mujoco.MjData, camera_id: int) -> np.ndarray:
    """Camera-to-world 4 x 4 pose of camera ``camera_id``, OpenCV axes."""
    pose = np.eye(4)
    pose[:3, :3] = data.cam_xmat[camera_id].reshape(3, 3) @ _MUJOCO_TO_OPENCV
    pose[:3, 3] = data.cam_xpos[camera_id]
    return pose


def deproject(u: float, v: float, depth: float, intrinsics: np.ndarray, extrinsics: np.ndarray):
    """World point (3,) seen at pixel (``u``, ``v``) with camera-frame depth ``depth``."""
    point = np.array(
        [
            (u - intrinsics[0, 2]) * depth / intrinsics[0, 0],
            (v - intrinsics[1, 2]) * depth / intrinsics[1, 1],
            depth,
            1.0,
        ]
    )
    return (extrinsics @ point)[:3]


class CameraRenderer:
    """Renders a model's fixed cameras offscreen; rebuild it (``close`` + new) for a new model."""

    def __init__(self, model: mujoco.MjModel, gl_context: object) -> None:
        """``gl_context`` comes from :func:`moka_rt.sim.gl.new_context`."""
        self._model = model
        self._gl = gl_context
        self._gl.make_current()
        self._context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_100.value)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._context)
        self._context.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._scene = mujoco.MjvScene(model, maxgeom=2000)
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = False
        self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = False
        self._scene.flags[mujoco.mjtRndFlag.mjRND_SKYBOX] = False
        self._option = mujoco.MjvOption()
        self._camera = mujoco.MjvCamera()
        self._camera.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self.max_width = model.vis.global_.offwidth
        self.max_height = model.vis.global_.offheight

    def close(self) -> None:
        """Free the render context (the GL context belongs to the caller)."""
        if self._context is not None:
            self._gl.make_current()
            self._context.free()
            self._context = None

    def camera_id(self, camera: str) -> int:
        camera_id = mujoco.mj_name2id(self._model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if camera_id < 0:
            names = [self._model.camera(i).name for i in range(self._model.ncam)]
            raise UnknownCameraError(f"camera {camera!r} not found; cameras: {names}")
        return camera_id

    def _rect(self, width: int, height: int) -> mujoco.MjrRect:
        if width > self.max_width or height > self.max_height:
            raise RenderSizeError(
                f"image {width}x{height} is larger than the offscreen buffer "
                f"{self.max_width}x{self.max_height}; build the world with a larger render_size"
            )
        return mujoco.MjrRect(0, 0, width, height)

    def _update(self, data: mujoco.MjData, camera_id: int) -> None:
        self._camera.fixedcamid = camera_id
        mujoco.mjv_updateScene(
            self._model,
            data,
            self._option,
            None,
            self._camera,
            mujoco.mjtCatBit.mjCAT_ALL.value,
            self._scene,
        )

    def render(
        self,
        data: mujoco.MjData,
        camera: str,
        width: int,
        height: int,
        *,
        segmentation: bool = False,
    ) -> tuple[CameraImage, np.ndarray | None]:
        """RGB-D frame of ``camera``, and with ``segmentation`` the geom id of every pixel
        (int32 H x W, -1 where no geom is seen)."""
        camera_id = self.camera_id(camera)
        rect = self._rect(width, height)
        self._gl.make_current()
        self._update(data, camera_id)
        rgb = np.empty((height, width, 3), dtype=np.uint8)
        raw_depth = np.empty((height, width), dtype=np.float32)
        mujoco.mjr_render(rect, self._scene, self._context)
        mujoco.mjr_readPixels(rgb, raw_depth, rect, self._context)
        geom_ids = self._segment(rect, width, height) if segmentation else None
        fovy = float(self._model.cam_fovy[camera_id])
        image = CameraImage(
            rgb=np.flipud(rgb),
            depth=np.flipud(self._metric_depth(raw_depth)),
            intrinsics=intrinsics_matrix(fovy, width, height),
            extrinsics=extrinsics_matrix(data, camera_id),
            camera=camera,
            time=float(data.time),
        )
        return image, geom_ids

    def _metric_depth(self, raw: np.ndarray) -> np.ndarray:
        # Inverts OpenGL's perspective depth mapping, as mujoco.Renderer does.
        extent = self._model.stat.extent
        near = self._model.vis.map.znear * extent
        far = self._model.vis.map.zfar * extent
        c_coef = 0.5 * (far + near) / (far - near) - 0.5
        d_coef = far * near / (far - near)
        return (d_coef / (raw.astype(np.float64) + c_coef)).astype(np.float32)

    def _segment(self, rect: mujoco.MjrRect, width: int, height: int) -> np.ndarray:
        flags = self._scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = True
        flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = True
        try:
            mujoco.mjr_render(rect, self._scene, self._context)
            colours = np.empty((height, width, 3), dtype=np.uint8)
            mujoco.mjr_readPixels(colours, None, rect, self._context)
        finally:
            flags[mujoco.mjtRndFlag.mjRND_SEGMENT] = False
            flags[mujoco.mjtRndFlag.mjRND_IDCOLOR] = False
        # Each pixel's colour is its segment id + 1 in little-endian bytes (0: no geom).
        segment_ids = colours[..., 0].astype(np.uint32)
        segment_ids |= colours[..., 1].astype(np.uint32) << 8
        segment_ids |= colours[..., 2].astype(np.uint32) << 16
        ngeom = self._scene.ngeom
        lookup = np.full(ngeom + 1, -1, dtype=np.int32)
        for geom in self._scene.geoms[:ngeom]:
            if geom.segid >= 0 and geom.objtype == mujoco.mjtObj.mjOBJ_GEOM:
                lookup[geom.segid + 1] = geom.objid
        return lookup.take(np.flipud(segment_ids), mode="clip")
