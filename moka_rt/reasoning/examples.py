"""In-context examples: successful (annotated image, subtask, reply) triples kept on disk.

MOKA bootstraps its low-level prompt with 2-3 earlier successes. Each example is a directory
``<root>/<task>/seed<seed>-k<subtask>-<digest>/`` with ``image.png`` and ``example.json``
(task, seed, subtask index, subtask, reply text, the MarkSet that was drawn). Directories are
written under a temporary name and renamed, so a crash never leaves half an example.
:meth:`ExampleStore.select` is deterministic: the same store and arguments give the same list.
"""

from __future__ import annotations

import hashlib
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec

from moka_rt.msgs import MarkSet, PlannedSubtask


class ExampleStoreError(Exception):
    """An example directory that cannot be read."""


@dataclass(frozen=True)
class Example:
    """One successful low-level exchange."""

    image_png: bytes
    subtask: PlannedSubtask
    reply_text: str
    task: str
    seed: int
    subtask_index: int = 0
    markset: MarkSet | None = None


class _Record(msgspec.Struct, kw_only=True):
    task: str
    seed: int
    subtask_index: int
    subtask: PlannedSubtask
    reply: str
    markset: MarkSet | None = None


_decoder = msgspec.json.Decoder(_Record)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name) or "_"


class ExampleStore:
    """A directory of examples."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)

    def save(self, example: Example) -> Path:
        """Write ``example`` and return its directory (an identical example is written once)."""
        record = _Record(
            task=example.task,
            seed=example.seed,
            subtask_index=example.subtask_index,
            subtask=example.subtask,
            reply=example.reply_text,
            markset=example.markset,
        )
        data = msgspec.json.format(msgspec.json.encode(record), indent=2)
        digest = hashlib.sha256(data + example.image_png).hexdigest()[:12]
        name = f"seed{example.seed}-k{example.subtask_index}-{digest}"
        final = self.root / _safe(example.task) / name
        if final.exists():
            return final
        staging = final.with_name(f".{name}.tmp")
        staging.mkdir(parents=True, exist_ok=True)
        (staging / "image.png").write_bytes(example.image_png)
        (staging / "example.json").write_bytes(data)
        staging.rename(final)
        return final

    def load(self, directory: Path) -> Example:
        """The example stored in ``directory``."""
        try:
            record = _decoder.decode((directory / "example.json").read_bytes())
            image = (directory / "image.png").read_bytes()
        except (OSError, msgspec.DecodeError) as exc:
            raise ExampleStoreError(
                f"example {directory} is unreadable ({exc}); expected image.png and a valid "
                "example.json"
            ) from None
        return Example(
            image_png=image,
            subtask=record.subtask,
            reply_text=record.reply,
            task=record.task,
            seed=record.seed,
            subtask_index=record.subtask_index,
            markset=record.markset,
        )

    def examples(self) -> list[Example]:
        """Every stored example, in a fixed order (task, subtask index, seed, directory)."""
        if not self.root.is_dir():
            return []
        directories = [
            d for d in self.root.glob("*/*") if d.is_dir() and not d.name.startswith(".")
        ]
        loaded = [(self.load(d), d.name) for d in directories]
        loaded.sort(key=lambda pair: _order(pair[0], pair[1]))
        return [example for example, _ in loaded]

    def select(
        self,
        n: int,
        *,
        exclude_seed: int | None = None,
        task: str | None = None,
        subtask_index: int | None = None,
    ) -> list[Example]:
        """Up to ``n`` examples of ``task`` (any when None) and ``subtask_index``, never from
        episode seed ``exclude_seed`` (the episode being run must not see its own answer)."""
        chosen = [
            e
            for e in self.examples()
            if (task is None or e.task == task)
            and (subtask_index is None or e.subtask_index == subtask_index)
            and e.seed != exclude_seed
        ]
        return chosen[: max(n, 0)]


def _order(example: Example, name: str) -> tuple[Any, ...]:
    return (example.task, example.subtask_index, example.seed, name)
