"""Pictures of the scenes: a top view with object names written at their centres, and a grid.

Used for the README's overview of the evaluation tasks.
"""

from __future__ import annotations

import math

import cv2
import numpy as np

from moka_rt.sim.world import SimWorld


def _label(image: np.ndarray, text: str, centre: tuple[int, int]) -> None:
    """Write ``text`` centred at ``centre``: white letters on a black outline."""
    font, scale = cv2.FONT_HERSHEY_SIMPLEX, 0.5
    (width, height), _ = cv2.getTextSize(text, font, scale, 1)
    origin = (int(centre[0] - width / 2), int(centre[1] + height / 2))
    cv2.putText(image, text, origin, font, scale, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(image, text, origin, font, scale, (255, 255, 255), 1, cv2.LINE_AA)


def render_scene_picture(task_name: str, seed: int = 0, camera: str = "top") -> np.ndarray:
    """RGB top view of ``task_name`` at ``seed`` with each visible object's name on its centre
    (the distance-transform maximum of its mask, which lies inside even a ring), the task name
    in the top left corner."""
    world = SimWorld(task_name, seed)
    try:
        image, geoms = world.render_with_segmentation(camera)
        picture = np.ascontiguousarray(image.rgb)
        for name in world.objects.visible(geoms):
            mask = world.objects.mask(geoms, name).astype(np.uint8)
            distance = cv2.distanceTransform(mask, cv2.DIST_L2, 5)
            row, col = np.unravel_index(int(np.argmax(distance)), distance.shape)
            _label(picture, name, (int(col), int(row)))
        cv2.putText(picture, task_name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 3)
        cv2.putText(picture, task_name, (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (255, 255, 0), 1)
        return picture
    finally:
        world.close()


def overview_grid(images: list[np.ndarray], columns: int | None = None) -> np.ndarray:
    """One image with ``images`` (same size, RGB) in rows of ``columns`` (about square if None);
    empty cells are black."""
    if not images:
        raise ValueError("overview_grid needs at least one image")
    height, width = images[0].shape[:2]
    if any(image.shape[:2] != (height, width) for image in images):
        raise ValueError(f"all images must be {width}x{height} like the first")
    columns = columns or math.ceil(math.sqrt(len(images)))
    rows = math.ceil(len(images) / columns)
    grid = np.zeros((rows * height, columns * width, 3), dtype=np.uint8)
    for index, image in enumerate(images):
        row, col = divmod(index, columns)
        grid[row * height : (row + 1) * height, col * width : (col + 1) * width] = image
    return grid
