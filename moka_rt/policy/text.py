"""The instruction as a fixed-size vector: a hashed bag of words and word pairs.

No downloaded text model: lower-cased words and adjacent word pairs are hashed (CRC-32, stable
across processes and machines) into ``dim`` buckets with a hashed sign, and the counts are
scaled to unit length. Instructions that share words get similar vectors; a tiny learned layer
on top is enough for the handful of tasks a simulated dataset holds.
"""

from __future__ import annotations

import itertools
import re
import zlib

import numpy as np

_WORD = re.compile(r"[a-z0-9]+")


def instruction_tokens(instruction: str) -> list[str]:
    """Words and adjacent word pairs of an instruction, lower-cased."""
    words = _WORD.findall(instruction.lower())
    return words + [f"{a} {b}" for a, b in itertools.pairwise(words)]


def encode_instruction(instruction: str, dim: int = 256) -> np.ndarray:
    """The hashed bag-of-words vector (float32, ``dim``, unit length or all zeros)."""
    if dim <= 0:
        raise ValueError(f"instruction vector size must be positive, got {dim}")
    vector = np.zeros(dim, dtype=np.float32)
    for token in instruction_tokens(instruction):
        code = zlib.crc32(token.encode())
        vector[code % dim] += 1.0 if (code >> 31) & 1 else -1.0
    norm = float(np.linalg.norm(vector))
    return vector / norm if norm > 0 else vector
