"""Segmenters: HttpSegmenter against the reference server on 127.0.0.1 (ok, not found, error
replies, timeouts, retries) and SimSegmenter's empty-mask check."""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import httpx
import numpy as np
import pytest

from moka_rt.perception import (
    HttpSegmenter,
    ObjectNotFoundError,
    Segmenter,
    SegmenterError,
    SegmenterTimeoutError,
    SegmentMask,
    SimSegmenter,
)
from moka_rt.perception.segmenter_server import ReplyError, SegmenterServer, SegmentFn

H, W = 60, 80


def picture() -> np.ndarray:
    rgb = np.full((H, W, 3), 90, dtype=np.uint8)
    rgb[10:30, 5:25] = (255, 0, 0)  # the red cup
    rgb[35:55, 40:75] = (0, 0, 255)  # the blue plate
    return rgb


def colour_segmenter(rgb: np.ndarray, names: list[str], threshold: float | None) -> dict:
    colours = {"cup": (255, 0, 0), "plate": (0, 0, 255)}
    return {
        name: SegmentMask(np.all(rgb == colours[name], axis=2), 0.9)
        for name in names
        if name in colours
    }


@contextmanager
def serving(fn: SegmentFn) -> Iterator[str]:
    with SegmenterServer(fn, host="127.0.0.1", port=0).start() as server:
        yield server.url


class Sleeps:
    """Records backoff delays without waiting them out."""

    def __init__(self) -> None:
        self.delays: list[float] = []

    async def __call__(self, delay: float) -> None:
        self.delays.append(delay)


async def test_ok_reply_gives_the_masks() -> None:
    rgb = picture()
    with serving(colour_segmenter) as url:
        async with HttpSegmenter(url, timeout_s=5) as segmenter:
            masks = await segmenter.segment(rgb, ["cup", "plate"])
    assert set(masks) == {"cup", "plate"}
    assert np.array_equal(masks["cup"].mask, np.all(rgb == (255, 0, 0), axis=2))
    assert masks["cup"].mask.sum() == 400 and masks["plate"].mask.sum() == 700
    assert masks["plate"].score == pytest.approx(0.9)


async def test_threshold_is_sent() -> None:
    seen = []

    def fn(rgb: np.ndarray, names: list[str], threshold: float | None) -> dict:
        seen.append(threshold)
        return colour_segmenter(rgb, names, threshold)

    with serving(fn) as url:
        async with HttpSegmenter(url, threshold=0.35) as segmenter:
            await segmenter.segment(picture(), ["cup"])
    assert seen == [0.35]


@pytest.mark.parametrize("reply", ["omitted", "empty mask"])
async def test_name_not_found_raises(reply: str) -> None:
    def fn(rgb: np.ndarray, names: list[str], threshold: float | None) -> dict:
        found = colour_segmenter(rgb, ["cup"], threshold)
        if reply == "empty mask":
            found["broom"] = np.zeros((H, W), dtype=bool)
        return found

    with serving(fn) as url:
        async with HttpSegmenter(url) as segmenter:
            with pytest.raises(ObjectNotFoundError, match=r"found no object for 'broom'") as info:
                await segmenter.segment(picture(), ["cup", "broom"])
    assert info.value.missing == ["broom"] and info.value.found == ["cup"]
    assert url in str(info.value)


async def test_error_reply_is_not_retried() -> None:
    calls = []

    def fn(rgb: np.ndarray, names: list[str], threshold: float | None) -> dict:
        calls.append(names)
        raise ReplyError(400, "unknown prompt syntax")

    with serving(fn) as url:
        async with HttpSegmenter(url, sleep=Sleeps()) as segmenter:
            with pytest.raises(SegmenterError, match="HTTP 400: unknown prompt syntax"):
                await segmenter.segment(picture(), ["cup"])
    assert len(calls) == 1


async def test_server_exception_is_a_500_and_retried() -> None:
    def fn(rgb: np.ndarray, names: list[str], threshold: float | None) -> dict:
        raise RuntimeError("CUDA out of memory")

    sleeps = Sleeps()
    with serving(fn) as url:
        async with HttpSegmenter(url, max_retries=2, sleep=sleeps) as segmenter:
            with pytest.raises(SegmenterError, match=r"after 3 attempts: HTTP 500.*out of memory"):
                await segmenter.segment(picture(), ["cup"])
    assert sleeps.delays == [0.5, 1.0]


async def test_timeout_with_a_sleeping_server() -> None:
    def fn(rgb: np.ndarray, names: list[str], threshold: float | None) -> dict:
        time.sleep(1.5)
        return colour_segmenter(rgb, names, threshold)

    with serving(fn) as url:
        async with HttpSegmenter(url, timeout_s=0.3) as segmenter:
            start = time.monotonic()
            with pytest.raises(SegmenterTimeoutError, match=r"did not answer within 0.3 s"):
                await segmenter.segment(picture(), ["cup"])
            assert time.monotonic() - start < 1.2


async def test_retries_on_503_then_success() -> None:
    calls = []

    def fn(rgb: np.ndarray, names: list[str], threshold: float | None) -> dict:
        calls.append(names)
        if len(calls) < 3:
            raise ReplyError(503, "model loading", retry_after_s=0.25)
        return colour_segmenter(rgb, names, threshold)

    sleeps = Sleeps()
    with serving(fn) as url:
        async with HttpSegmenter(url, max_retries=3, sleep=sleeps) as segmenter:
            masks = await segmenter.segment(picture(), ["plate"])
    assert masks["plate"].mask.sum() == 700
    assert len(calls) == 3
    assert sleeps.delays == [0.25, 0.25], "Retry-After is honoured"


async def test_connection_refused_is_retried_then_reported() -> None:
    with serving(colour_segmenter) as url:
        pass  # the port is free again once the server is closed
    sleeps = Sleeps()
    async with HttpSegmenter(url, max_retries=2, backoff_s=0.1, sleep=sleeps) as segmenter:
        with pytest.raises(SegmenterError, match=r"segmenter at .* after 3 attempts: connection"):
            await segmenter.segment(picture(), ["cup"])
    assert sleeps.delays == [0.1, 0.2]


async def test_malformed_reply_names_the_server() -> None:
    transport = httpx.MockTransport(lambda request: httpx.Response(200, json={"mask": []}))
    async with httpx.AsyncClient(transport=transport) as client:
        segmenter = HttpSegmenter("http://seg.example:9000/", client=client)
        with pytest.raises(SegmenterError, match=r"seg.example:9000/segment sent a malformed"):
            await segmenter.segment(picture(), ["cup"])


async def test_server_rejects_bad_requests() -> None:
    with serving(colour_segmenter) as url:
        async with httpx.AsyncClient() as client:
            bad = await client.post(f"{url}/segment", json={"image": "AAAA", "names": ["cup"]})
            wrong_path = await client.post(f"{url}/masks", json={})
            health = await client.get(f"{url}/health")
    assert bad.status_code == 400 and "bad request" in bad.json()["error"]
    assert wrong_path.status_code == 404
    assert health.json() == {"status": "ok"}


async def test_sim_segmenter_accepts_arrays_and_checks_them() -> None:
    rgb = picture()

    async def from_sim(names: list[str]) -> dict:
        masks = {"cup": np.all(rgb == (255, 0, 0), axis=2).astype(np.uint8) * 7}
        masks["glasses"] = np.zeros((H, W), dtype=np.uint8)  # occluded: nothing visible
        return masks

    segmenter = SimSegmenter(from_sim)
    masks = await segmenter.segment(rgb, ["cup"])
    assert masks["cup"].mask.dtype == bool and masks["cup"].mask.sum() == 400
    assert masks["cup"].score == 1.0
    with pytest.raises(ObjectNotFoundError, match=r"simulator segmentation found no object"):
        await segmenter.segment(rgb, ["cup", "glasses"])
    with pytest.raises(ObjectNotFoundError, match=r"'vase'"):
        await segmenter.segment(rgb, ["vase"])
    with pytest.raises(SegmenterError, match=r"\(60, 80\) mask for 'cup'; expected \(30, 80\)"):
        await segmenter.segment(rgb[:30], ["cup"])


def test_both_backends_are_segmenters() -> None:
    assert isinstance(SimSegmenter(lambda names: None), Segmenter)
    assert isinstance(HttpSegmenter("http://127.0.0.1:1"), Segmenter)
