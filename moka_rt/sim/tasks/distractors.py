"""Distractor objects (a mug, an apple, a book...) that share the table with a task's objects."""

from __future__ import annotations

from collections.abc import Callable, Sequence

import mujoco
import numpy as np

from moka_rt.sim.tasks.objects import BOX, CAPSULE, CYLINDER, SPHERE, add_geom, add_object


def _mug(body: mujoco.MjsBody, rgba: Sequence[float]) -> None:
    add_geom(body, "mug/cup", CYLINDER, (0.035, 0.045), (0, 0, 0.045), rgba, mass=0.12, grip=True)
    add_geom(body, "mug/handle", BOX, (0.012, 0.005, 0.025), (0.045, 0, 0.05), rgba, mass=0.01)


def _apple(body: mujoco.MjsBody, rgba: Sequence[float]) -> None:
    add_geom(body, "apple/fruit", SPHERE, (0.035,), (0, 0, 0.035), rgba, mass=0.12, grip=True)
    add_geom(
        body,
        "apple/stalk",
        CYLINDER,
        (0.003, 0.008),
        (0, 0, 0.075),
        (0.35, 0.25, 0.1, 1),
        mass=0.002,
    )


def _book(body: mujoco.MjsBody, rgba: Sequence[float]) -> None:
    add_geom(body, "book/cover", BOX, (0.07, 0.05, 0.012), (0, 0, 0.012), rgba, mass=0.2, grip=True)


def _banana(body: mujoco.MjsBody, rgba: Sequence[float]) -> None:
    add_geom(
        body,
        "banana/fruit",
        CAPSULE,
        (0.017,),
        rgba=rgba,
        fromto=(-0.06, 0, 0.017, 0.06, 0.02, 0.017),
        mass=0.12,
        grip=True,
    )


def _can(body: mujoco.MjsBody, rgba: Sequence[float]) -> None:
    add_geom(body, "can/body", CYLINDER, (0.032, 0.06), (0, 0, 0.06), rgba, mass=0.1, grip=True)


def _sponge(body: mujoco.MjsBody, rgba: Sequence[float]) -> None:
    add_geom(
        body, "sponge/foam", BOX, (0.045, 0.03, 0.018), (0, 0, 0.018), rgba, mass=0.03, grip=True
    )


DISTRACTORS: dict[
    str, tuple[Callable[[mujoco.MjsBody, Sequence[float]], None], tuple[float, ...]]
] = {
    "mug": (_mug, (0.2, 0.45, 0.8, 1.0)),
    "apple": (_apple, (0.8, 0.1, 0.1, 1.0)),
    "book": (_book, (0.3, 0.6, 0.3, 1.0)),
    "banana": (_banana, (0.95, 0.85, 0.2, 1.0)),
    "can": (_can, (0.75, 0.75, 0.78, 1.0)),
    "sponge": (_sponge, (0.95, 0.9, 0.3, 1.0)),
}
"""Distractor name -> (builder adding its geoms to its body, base colour)."""

DISTRACTOR_RADIUS = 0.07
"""Footprint radius (m) a distractor slot must keep free around its centre."""


def add_distractors(
    spec: mujoco.MjSpec,
    rng: np.random.Generator,
    slots: Sequence[np.ndarray],
    top_z: float,
    exclude: Sequence[str] = (),
) -> tuple[str, ...]:
    """Put one or two distractors on free ``slots`` (table xy points); returns their names."""
    names = [n for n in DISTRACTORS if n not in exclude]
    count = int(rng.integers(1, 3)) if len(slots) > 1 else 1
    chosen = rng.choice(len(names), size=count, replace=False)
    spots = rng.choice(len(slots), size=count, replace=False)
    added = []
    for name_index, slot_index in zip(chosen, spots, strict=True):
        name = names[int(name_index)]
        build, rgba = DISTRACTORS[name]
        xy = np.asarray(slots[int(slot_index)]) + rng.uniform(-0.01, 0.01, size=2)
        body = add_object(spec, name, (xy[0], xy[1], top_z), float(rng.uniform(-np.pi, np.pi)))
        build(body, vary_colour(rng, rgba))
        added.append(name)
    return tuple(added)


def vary_colour(
    rng: np.random.Generator, rgba: Sequence[float], amount: float = 0.06
) -> list[float]:
    """``rgba`` with each colour channel moved by up to ``amount`` (alpha kept)."""
    rgb = np.clip(np.asarray(rgba[:3]) + rng.uniform(-amount, amount, size=3), 0.0, 1.0)
    return [*(float(c) for c in rgb), float(rgba[3])]
