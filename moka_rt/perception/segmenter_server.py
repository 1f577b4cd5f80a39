"""A small reference server for the segmentation contract of :mod:`moka_rt.perception.segmenter`,
around any Python callable. Tests use it; it is also the template for serving a real model.

Wrapping a model (GroundedSAM or any text-prompted segmenter)::

    def segment(rgb, names, threshold):
        # rgb: H x W x 3 uint8 RGB; names: list of str; threshold: float or None
        return {name: SegmentMask(mask, score) for name, mask, score in my_model(rgb, names)}

    with SegmenterServer(segment, host="0.0.0.0", port=8765) as server:
        server.serve_forever()

The callable returns ``{name: SegmentMask | array}`` (arrays count as score 1); names it leaves
out are reported as not found. It may raise :class:`ReplyError` to answer with a given status
(e.g. 503 while the model loads); any other exception answers 500. ``GET /health`` answers
``{"status": "ok"}``.
"""

from __future__ import annotations

import base64
import json
import logging
import sys
import threading
from collections.abc import Callable, Mapping
from http import HTTPStatus
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer

import numpy as np

from moka_rt.perception.annotate import mask_box
from moka_rt.perception.errors import PerceptionError
from moka_rt.perception.png import decode_png, encode_png
from moka_rt.perception.segmenter import SegmentMask

logger = logging.getLogger(__name__)

SegmentFn = Callable[[np.ndarray, list[str], float | None], Mapping[str, SegmentMask | np.ndarray]]


class ReplyError(Exception):
    """Raised by a segment callable to answer with ``status`` and ``message``."""

    def __init__(self, status: int, message: str, retry_after_s: float | None = None) -> None:
        super().__init__(message)
        self.status = status
        self.message = message
        self.retry_after_s = retry_after_s


class SegmenterServer:
    """Serves ``segment_fn`` on ``http://host:port`` (port 0 picks a free port)."""

    def __init__(self, segment_fn: SegmentFn, host: str = "127.0.0.1", port: int = 0) -> None:
        handler = type("_BoundHandler", (_Handler,), {"segment_fn": staticmethod(segment_fn)})
        self._httpd = _Server((host, port), handler)
        self._thread: threading.Thread | None = None

    @property
    def url(self) -> str:
        """Base URL to give :class:`~moka_rt.perception.segmenter.HttpSegmenter`."""
        host, port = self._httpd.server_address[:2]
        return f"http://{host}:{port}"

    def start(self) -> SegmenterServer:
        """Serve on a background thread."""
        # A short poll interval lets close() return quickly.
        self._thread = threading.Thread(
            target=self._httpd.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True
        )
        self._thread.start()
        return self

    def serve_forever(self) -> None:
        """Serve on this thread until :meth:`close` is called from another one."""
        self._httpd.serve_forever()

    def close(self) -> None:
        """Stop serving and release the port."""
        if self._thread is not None:
            self._httpd.shutdown()
            self._thread.join()
            self._thread = None
        self._httpd.server_close()

    def __enter__(self) -> SegmenterServer:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def handle_error(self, request: object, client_address: tuple[str, int]) -> None:
        # A client that gave up (its timeout) closes the socket before the reply is written.
        error = sys.exc_info()[1]
        if isinstance(error, (BrokenPipeError, ConnectionResetError)):
            logger.info("client %s left before the reply: %s", client_address, error)
        else:
            logger.exception("request from %s failed", client_address)


class _Handler(BaseHTTPRequestHandler):
    segment_fn: SegmentFn
    protocol_version = "HTTP/1.1"

    def do_GET(self) -> None:
        if self.path == "/health":
            self._reply(HTTPStatus.OK, {"status": "ok"})
        else:
            self._reply(HTTPStatus.NOT_FOUND, {"error": f"unknown path {self.path!r}"})

    def do_POST(self) -> None:
        length = int(self.headers.get("content-length") or 0)
        body = self.rfile.read(length)
        if self.path != "/segment":
            self._reply(
                HTTPStatus.NOT_FOUND, {"error": f"unknown path {self.path!r}; use /segment"}
            )
            return
        try:
            rgb, names, threshold = _parse_request(body)
        except (ValueError, KeyError, TypeError, PerceptionError) as error:
            self._reply(HTTPStatus.BAD_REQUEST, {"error": f"bad request: {error}"})
            return
        try:
            result = self.segment_fn(rgb, names, threshold)
        except ReplyError as error:
            headers = {}
            if error.retry_after_s is not None:
                headers["Retry-After"] = f"{error.retry_after_s:g}"
            self._reply(error.status, {"error": error.message}, headers)
            return
        except Exception as error:
            logger.exception("segment callable failed")
            self._reply(
                HTTPStatus.INTERNAL_SERVER_ERROR, {"error": f"segmentation failed: {error}"}
            )
            return
        self._reply(HTTPStatus.OK, {"masks": [_mask_entry(n, v) for n, v in result.items()]})

    def _reply(
        self, status: int, payload: object, headers: Mapping[str, str] | None = None
    ) -> None:
        data = json.dumps(payload).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(data)))
        for key, value in (headers or {}).items():
            self.send_header(key, value)
        self.end_headers()
        self.wfile.write(data)

    def log_message(self, format: str, *args: object) -> None:
        logger.debug("%s " + format, self.address_string(), *args)


def _parse_request(body: bytes) -> tuple[np.ndarray, list[str], float | None]:
    request = json.loads(body)
    rgb = decode_png(base64.b64decode(request["image"], validate=True))
    if rgb.ndim != 3:
        raise ValueError(f"image must be an RGB PNG, got shape {rgb.shape}")
    names = request["names"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise ValueError("names must be a list of strings")
    threshold = request.get("threshold")
    return rgb, names, None if threshold is None else float(threshold)


def _mask_entry(name: str, value: SegmentMask | np.ndarray) -> dict[str, object]:
    entry = value if isinstance(value, SegmentMask) else SegmentMask(np.asarray(value) != 0, 1.0)
    mask = np.asarray(entry.mask) != 0
    if not mask.any():
        return {"name": name, "score": 0.0}
    return {
        "name": name,
        "score": float(entry.score),
        "mask": base64.b64encode(encode_png(mask)).decode("ascii"),
        "box": list(mask_box(mask)),
    }
