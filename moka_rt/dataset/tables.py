"""The parquet tables of the layout, built and read with pyarrow: a frame table per episode,
an episode-metadata row, and the task table (with the pandas metadata that makes
``pandas.read_parquet`` give the task text as the index, as LeRobot expects)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from moka_rt.dataset.errors import DatasetFormatError, MissingDependencyError
from moka_rt.dataset.layout import SUBTASK_KEY


def pyarrow():
    """The ``pyarrow`` and ``pyarrow.parquet`` modules, or an error saying how to install."""
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise MissingDependencyError(
            "writing or reading datasets needs pyarrow: pip install 'moka-rt[dataset]'"
        ) from None
    return pa, pq


def _fixed_list(values: np.ndarray, dtype):
    pa, _ = pyarrow()
    width = values.shape[1]
    flat = pa.array(np.ascontiguousarray(values, dtype=np.float32).reshape(-1), type=dtype)
    return pa.FixedSizeListArray.from_arrays(flat, width)


def frame_table(
    *,
    state: np.ndarray,
    action: np.ndarray,
    subtask_index: np.ndarray,
    episode_index: int,
    dataset_from_index: int,
    task_index: int,
    fps: int,
):
    """The rows of one episode: ``timestamp`` is ``frame_index / fps`` (LeRobot's convention)."""
    pa, _ = pyarrow()
    length = len(state)
    frame_index = np.arange(length, dtype=np.int64)
    return pa.table(
        {
            "observation.state": _fixed_list(state, pa.float32()),
            "action": _fixed_list(action, pa.float32()),
            SUBTASK_KEY: pa.array(subtask_index.astype(np.int64)),
            "timestamp": pa.array((frame_index / fps).astype(np.float32)),
            "frame_index": pa.array(frame_index),
            "episode_index": pa.array(np.full(length, episode_index, dtype=np.int64)),
            "index": pa.array(frame_index + dataset_from_index),
            "task_index": pa.array(np.full(length, task_index, dtype=np.int64)),
        }
    )


def read_vector(table, column: str, source: str) -> np.ndarray:
    """A fixed-size-list column as a T x D float32 array."""
    if column not in table.column_names:
        raise DatasetFormatError(f"{source}: no column {column!r}; columns: {table.column_names}")
    values = table.column(column).combine_chunks()
    width = values.type.list_size
    return values.flatten().to_numpy(zero_copy_only=False).reshape(-1, width).astype(np.float32)


def write_table(table, path: Path) -> None:
    _, pq = pyarrow()
    pq.write_table(table, path, compression="zstd")


def read_table(path: Path):
    _, pq = pyarrow()
    try:
        return pq.read_table(path)
    except (OSError, ValueError) as exc:
        raise DatasetFormatError(f"{path}: not a readable parquet file: {exc}") from None


def episode_row_table(row: dict[str, Any]):
    """One episode's metadata row as a one-row table with the same schema for every episode
    (an empty list must not change a column's type: the files are concatenated on load)."""
    pa, _ = pyarrow()
    return pa.table(
        {name: pa.array([value], type=_row_type(name, value)) for name, value in row.items()}
    )


def _row_type(name: str, value: Any):
    pa, _ = pyarrow()
    if name.startswith("stats/"):
        if name.endswith("/count"):
            return pa.list_(pa.int64())
        depth = np.ndim(value)
        element = pa.float64()
        for _ in range(depth):
            element = pa.list_(element)
        return element
    if name in ("tasks", "moka_subtasks"):
        return pa.list_(pa.string())
    if name == "moka_subtask_starts":
        return pa.list_(pa.int64())
    if isinstance(value, bool):
        return pa.bool_()
    if isinstance(value, int):
        return pa.int64()
    if isinstance(value, float):
        return pa.float64()
    if isinstance(value, str):
        return pa.string()
    raise TypeError(f"episode metadata column {name!r} has an unsupported value {value!r}")


def tasks_table(tasks: Sequence[str]):
    """``meta/tasks.parquet``: a ``task_index`` column indexed by the task text."""
    pa, _ = pyarrow()
    table = pa.table(
        {"task_index": pa.array(range(len(tasks)), type=pa.int64()), "task": pa.array(tasks)}
    )
    pandas_meta = {
        "index_columns": ["task"],
        "column_indexes": [],
        "columns": [
            {
                "name": "task_index",
                "field_name": "task_index",
                "pandas_type": "int64",
                "numpy_type": "int64",
                "metadata": None,
            },
            {
                "name": "task",
                "field_name": "task",
                "pandas_type": "unicode",
                "numpy_type": "object",
                "metadata": None,
            },
        ],
        "creator": {"library": "pyarrow", "version": pa.__version__},
        "pandas_version": "2.2.0",
    }
    return table.replace_schema_metadata({"pandas": json.dumps(pandas_meta)})


def read_tasks(path: Path) -> list[str]:
    table = read_table(path)
    if "task" not in table.column_names or "task_index" not in table.column_names:
        raise DatasetFormatError(
            f"{path}: expected columns 'task' and 'task_index', found {table.column_names}"
        )
    order = np.argsort(table.column("task_index").to_numpy())
    texts = table.column("task").to_pylist()
    return [texts[i] for i in order]
