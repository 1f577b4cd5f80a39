"""Lossless PNG encoding of RGB images and single-channel masks.

Arrays in this project are RGB; OpenCV's codecs are BGR, so the channel swap lives here and
nowhere else.
"""

from __future__ import annotations

import cv2
import numpy as np

from moka_rt.perception.errors import PerceptionError

FAST_PARAMS = (
    [cv2.IMWRITE_PNG_FILTER, cv2.IMWRITE_PNG_FILTER_NONE]
    if hasattr(cv2, "IMWRITE_PNG_FILTER")
    else []
)
"""No row filter (where OpenCV can say so): a 640x480 marks image encodes in 2.5 ms instead of
6.0 (libpng's adaptive filtering tries five filters per row; ``bench_episode_work.py``) and is
no larger at zlib level 1."""


def encode_png(image: np.ndarray, *, compression: int = 1) -> bytes:
    """PNG bytes of an ``H x W`` (grey / mask) or ``H x W x 3`` RGB uint8 image.

    ``compression`` is zlib's level 0..9: PNG is lossless at every level, higher is smaller and
    slower. Rows are not filtered (:data:`FAST_PARAMS`). A bool mask is written as 0 / 255.
    """
    if image.dtype == bool:
        image = image.astype(np.uint8) * 255
    if image.dtype != np.uint8:
        raise PerceptionError(f"PNG encoding needs uint8 or bool pixels, got {image.dtype}")
    if image.ndim == 3 and image.shape[2] == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    elif image.ndim != 2:
        raise PerceptionError(f"PNG encoding needs H x W or H x W x 3, got shape {image.shape}")
    params = [cv2.IMWRITE_PNG_COMPRESSION, compression, *FAST_PARAMS]
    ok, buffer = cv2.imencode(".png", image, params)
    if not ok:
        raise PerceptionError(f"OpenCV could not encode a {image.shape} image as PNG")
    return buffer.tobytes()


def decode_png(data: bytes) -> np.ndarray:
    """Pixels of PNG bytes: ``H x W`` for a grey image, ``H x W x 3`` RGB for a colour one."""
    image = cv2.imdecode(np.frombuffer(data, dtype=np.uint8), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise PerceptionError(f"not a decodable PNG ({len(data)} bytes)")
    if image.dtype != np.uint8:
        raise PerceptionError(f"PNG holds {image.dtype} pixels; expected 8-bit")
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2RGB)
    if image.ndim == 3:
        return cv2.cvtColor(image, cv2.COLOR_BGR2RGB)
    return image
