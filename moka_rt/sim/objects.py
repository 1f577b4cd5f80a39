"""Task objects by name: geom -> object lookup for segmentation, aliases, ground-truth poses.

An object is a body that the task added directly under the world body; all geoms of its subtree
belong to it. Names are matched case-insensitively with spaces, hyphens and underscores treated
alike, so "glasses case", "Glasses-Case" and "glasses_case" are the same name.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import mujoco
import numpy as np

from moka_rt.sim.errors import UnknownObjectError


@dataclass(frozen=True)
class ObjectPose:
    """Pose of an object's root body: position (m) and orientation (w, x, y, z)."""

    pos: np.ndarray
    quat: np.ndarray


@dataclass(frozen=True)
class WorldTruth:
    """Privileged state: object poses and the positions of named parts (``<object>/<part>``)."""

    time: float
    objects: dict[str, ObjectPose]
    parts: dict[str, np.ndarray]


def normalise_name(name: str) -> str:
    return " ".join(name.lower().replace("_", " ").replace("-", " ").split())


class ObjectIndex:
    """Object names of one compiled model, and which geoms each name covers.

    Names that can be segmented: the task's root objects, every named body inside them (a
    drawer inside its cabinet), and the task's groups (several free bodies as one object, e.g.
    "trash"); each covers the geoms of its bodies' subtrees. Listed as visible: root objects
    that belong to no group, and the groups.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        objects: Iterable[str],
        aliases: Mapping[str, tuple[str, ...]],
        groups: Mapping[str, tuple[str, ...]] | None = None,
    ) -> None:
        groups = dict(groups or {})
        self._ngeom = model.ngeom
        self.names = tuple(name for name in objects if name)
        self.bodies = {name: model.body(name).id for name in self.names}
        grouped = {body for members in groups.values() for body in members}
        self.listed = tuple(n for n in self.names if n not in grouped) + tuple(groups)
        members = {name: (name,) for name in self._bodies_inside(model)}
        members.update(groups)
        subtree_root = self._subtree_membership(model)
        self._covers: dict[str, np.ndarray] = {}
        for name, bodies in members.items():
            ids = {model.body(body).id for body in bodies}
            # One extra last entry: pixels that see no geom (id -1) belong to nothing.
            covers = np.zeros(model.ngeom + 1, dtype=bool)
            covers[:-1] = [bool(subtree_root[b] & ids) for b in model.geom_bodyid]
            self._covers[name] = covers
        self._lookup: dict[str, str] = {}
        for name in self._covers:
            for alias in (*aliases.get(name, ()), name):
                self._lookup[normalise_name(alias)] = name

    def _bodies_inside(self, model: mujoco.MjModel) -> list[str]:
        roots = set(self.bodies.values())
        return [
            model.body(b).name
            for b in range(1, model.nbody)
            if model.body_rootid[b] in roots and model.body(b).name
        ]

    @staticmethod
    def _subtree_membership(model: mujoco.MjModel) -> list[set[int]]:
        """For each body, itself and all its ancestors below the world."""
        chains: list[set[int]] = [set()]
        for body in range(1, model.nbody):
            chains.append(chains[model.body_parentid[body]] | {body})
        return chains

    def resolve(self, name: str) -> str | None:
        """The segmentable name a name or alias refers to, ``None`` if none."""
        return self._lookup.get(normalise_name(name))

    def mask(self, geom_ids: np.ndarray, name: str) -> np.ndarray:
        """Pixels (bool) of the resolved ``name`` in a geom-id image (-1 = no geom)."""
        return self._covers[name][geom_ids]

    def visible(self, geom_ids: np.ndarray) -> tuple[str, ...]:
        """Listed names (root objects and groups) that cover at least one pixel."""
        seen = np.zeros(self._ngeom + 1, dtype=bool)
        seen[np.unique(geom_ids)] = True
        return tuple(n for n in self.listed if np.any(self._covers[n] & seen))

    def masks(self, geom_ids: np.ndarray, names: Iterable[str]) -> dict[str, np.ndarray]:
        """Boolean mask per requested name, keyed by the name as given."""
        masks = {}
        for name in names:
            resolved = self.resolve(name)
            mask = self.mask(geom_ids, resolved) if resolved is not None else None
            if mask is None or not mask.any():
                why = "unknown" if resolved is None else f"{resolved!r} is not visible"
                raise UnknownObjectError(
                    f"cannot segment {name!r} ({why}); visible objects: "
                    f"{list(self.visible(geom_ids))}"
                )
            masks[name] = mask
        return masks
