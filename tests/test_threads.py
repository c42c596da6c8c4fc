"""Renderers and threads: a Renderer shared by threads takes one render at a
time (every image right, no crash), close() waits for a render in flight, and
separate renderers in separate threads render side by side."""
from __future__ import annotations

import threading

import numpy as np
import pytest

from vkpipe.errors import DeviceError
from vkpipe.renderer import Renderer
from vkpipe.scene import scene_from_dict

RENDERS_PER_THREAD = 1000


def _scene(surface: str, tessellation, **image):
    return scene_from_dict({"image": {"width": 32, "height": 24, **image},
                            "camera": {"eye": [0.0, 0.5, 4.0]},
                            "object": [{"surface": surface, "tessellation": tessellation,
                                        "rotate": {"axis": [1.0, 0.0, 0.0], "angle": 60.0}}]})


SCENES = [
    _scene("sphere", [12, 6]),
    _scene("torus", [16, 8], background=[0.2, 0.3, 0.4]),
    _scene("sphere", "auto", width=40),               # another target size
    _scene("cylinder", [8, 2], samples=4),            # and another pipeline and target
]


@pytest.fixture(scope="module")
def expected() -> list[np.ndarray]:
    """Each scene rendered on its own, in this thread."""
    with Renderer(validation=True) as alone:
        images = [alone.render(scene) for scene in SCENES]
        assert alone.validation_messages == []
    assert len({image.tobytes() for image in images}) == len(SCENES)
    return images


def _run(threads: list[threading.Thread]) -> None:
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()


def test_a_shared_renderer_renders_every_image_right_from_two_threads(expected):
    wrong: list[tuple[int, int]] = []
    failures: list[BaseException] = []
    with Renderer(validation=True) as shared:
        def work(offset: int) -> None:
            try:
                for i in range(RENDERS_PER_THREAD):
                    k = (i + offset) % len(SCENES)      # the threads alternate scenes out of step
                    if not np.array_equal(shared.render(SCENES[k]), expected[k]):
                        wrong.append((offset, i))
            except BaseException as error:           # reported below, not lost in the thread
                failures.append(error)

        _run([threading.Thread(target=work, args=(offset,)) for offset in (0, 1)])
        assert failures == [] and wrong == []
        assert shared.validation_messages == []


def test_separate_renderers_render_side_by_side(expected):
    results: dict[int, list[bool]] = {}
    failures: list[BaseException] = []
    renderers = [Renderer(validation=True) for _ in range(2)]
    try:
        start = threading.Barrier(2)

        def work(slot: int) -> None:
            try:
                start.wait()
                results[slot] = [np.array_equal(renderers[slot].render(SCENES[(i + slot) % len(SCENES)]),
                                                expected[(i + slot) % len(SCENES)]) for i in range(200)]
            except BaseException as error:
                failures.append(error)

        _run([threading.Thread(target=work, args=(slot,)) for slot in range(2)])
        assert failures == []
        assert results == {0: [True] * 200, 1: [True] * 200}
        assert all(r.validation_messages == [] for r in renderers)
    finally:
        for r in renderers:
            r.close()


def test_close_waits_for_a_render_in_flight_and_later_renders_raise(expected):
    """close() from another thread while one renders: the render in flight
    finishes with a right image, every later one raises DeviceError."""
    renderer = Renderer(validation=True)
    outcomes: list[object] = []
    rendering = threading.Event()

    def work() -> None:
        for i in range(100_000):
            k = i % len(SCENES)
            try:
                image = renderer.render(SCENES[k])
            except DeviceError as error:
                outcomes.append(error)
                return
            outcomes.append(np.array_equal(image, expected[k]))
            rendering.set()
        outcomes.append("never closed")

    thread = threading.Thread(target=work)
    thread.start()
    assert rendering.wait(60)
    renderer.close()
    thread.join()
    assert renderer.validation_messages == []
    *images, last = outcomes
    assert images and all(ok is True for ok in images)
    assert isinstance(last, DeviceError) and "closed" in str(last)
    with pytest.raises(DeviceError, match="closed"):
        renderer.render(SCENES[0])
    renderer.close()                                  # a second close is harmless
