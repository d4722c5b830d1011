"""Pictures of the world: one lap of the UGV on rough terrain as a contact sheet (PNG).

Off-screen rendering needs an OpenGL platform chosen **before** ``mujoco`` is imported, e.g.
``MUJOCO_GL=egl`` on a headless machine. Each frame gets its own renderer, whose new GL
context uploads the height field as it is at that moment (terrain revealed so far).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import mujoco
import numpy as np

from groundstation.errors import ConfigError
from groundstation.twin.path import paperclip
from groundstation.twin.terrain import Terrain
from groundstation.twin.ugv_controller import UgvController
from groundstation.twin.world import TerrainRevealer, World, WorldConfig


def _camera() -> mujoco.MjvCamera:
    cam = mujoco.MjvCamera()
    cam.type = mujoco.mjtCamera.mjCAMERA_FREE
    cam.lookat[:] = [0.0, 0.0, 0.0]
    cam.distance = 5.0
    cam.elevation = -55.0
    cam.azimuth = 120.0
    return cam


def render_lap(
    png_path: str | Path,
    speed: float = 0.5,
    seed: int | None = 2,
    frames: int = 6,
    size: tuple[int, int] = (360, 480),
    duration: float | None = None,
) -> np.ndarray:
    """Drive one lap of the paperclip and save ``frames`` snapshots side by side.

    Parameters
    ----------
    png_path : str or Path
        Where the PNG goes.
    speed : float
        UGV reference speed [m/s].
    seed : int or None
        Terrain seed (parts revealed 1.4 s apart as the car clears them); ``None`` is flat.
    frames : int
        Number of snapshots, evenly spaced in time.
    size : tuple of int
        (height, width) of each snapshot [px].
    duration : float, optional
        Length of the run [s]; one lap by default.

    Returns
    -------
    numpy.ndarray
        The contact sheet, (rows·height, 3·width, 3) uint8.
    """
    if frames < 1:
        raise ConfigError(f"frames must be >= 1, got {frames!r}")
    path = paperclip()
    terrain = Terrain(seed=seed)
    world = World(WorldConfig(car_position=(0.8, 0.0), car_yaw=np.pi / 2), terrain)
    controller = UgvController(path, speed)
    revealer = TerrainRevealer(interval=1.4) if seed is not None else None
    total = duration if duration is not None else path.length / speed
    n_steps = round(total / controller.period)
    shots = set(np.linspace(0, n_steps, frames).round().astype(int).tolist())
    substeps = round(controller.period / world.model.opt.timestep)
    images = []
    height, width = size
    for k in range(n_steps + 1):
        if k in shots:
            renderer = mujoco.Renderer(world.model, height, width)
            try:
                mujoco.mj_forward(world.model, world.data)
                renderer.update_scene(world.data, camera=_camera())
                images.append(renderer.render().copy())
            finally:
                renderer.close()
        if k == n_steps:
            break
        if revealer is not None:
            revealer(world)
        cmd = controller.update(world.car_state())
        world.set_ugv_command(cmd.steer, cmd.duty)
        world.step(substeps)
    columns = min(3, len(images))
    rows = -(-len(images) // columns)
    sheet = np.zeros((rows * height, columns * width, 3), dtype=np.uint8)
    for i, img in enumerate(images):
        r, c = divmod(i, columns)
        sheet[r * height : (r + 1) * height, c * width : (c + 1) * width] = img
    matplotlib.image.imsave(Path(png_path), sheet)
    return sheet
