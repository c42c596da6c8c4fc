"""pytest plugin: image regression tests against golden PNGs.

Installed with vkpipe (entry point ``pytest11``), so every pytest run in an
environment with vkpipe has it::

    def test_my_scene(assert_render):
        scene = vkpipe.load_scene("scenes/teapot.toml")
        assert_render(scene, "teapot")              # compares with golden/teapot.png

- ``assert_render(scene_or_image, name, *, tolerance=3, max_fraction=0.001, window=0)``
  (also available as ``image_regression`` where pytest-regressions is not
  installed: its own ``image_regression`` fixture, ``.check(png_bytes)``, is
  left alone): ``scene_or_image`` is a
  ``vkpipe.Scene``, a path to a scene file (``.toml``), or uint8 pixels
  (H, W, 3|4). Scenes are rendered by the fixture ``vkpipe_renderer`` (pytest
  scope "session": one Vulkan device for the whole test run; override it in a
  conftest.py to supply your own ``Renderer``). Returns the
  :class:`vkpipe.compare.Comparison` (or ``None`` when a golden is to be written).
- Goldens live beside the calling test file: ``golden/NAME.png``.
- ``pytest --vkpipe-update-goldens`` writes the goldens that are missing or
  that fail; goldens that pass are left byte for byte as they are. The files
  are written when the test run ends, and none at all when a golden name was
  used twice (two tests, or one test twice): that run writes nothing.
- Under pytest-xdist (``pytest -n N``) each worker process has its own
  ``vkpipe_renderer``. A golden name is claimed across the workers (in a
  folder the controller makes, by an atomic hard link per name), so a name
  used by tests on two workers fails the second as it does in one process;
  the workers hand the goldens to write to the controller (xdist's
  ``workeroutput``), which writes each once at the run's end, or none when a
  name was shared. A worker that crashes takes its pending goldens with it
  (that run fails anyway: run the update again).
- On failure the actual image, the golden and the diff picture
  (A | B | magnified difference map) are written to the failure folder, named
  in the failure message: ``--vkpipe-failure-dir``, else ``$VKPIPE_FAILURE_DIR``,
  else ``vkpipe-failures/`` under pytest's rootdir. CI uploads that folder.
- With the Vulkan validation layer on (``VKPIPE_VALIDATION=1``), a message
  from the layer during a render fails that test, and the shared renderer
  must end the run with none.

This module imports nothing heavy (numpy, Vulkan) until a fixture is used,
since pytest loads it in every test run of the environment.
"""
from __future__ import annotations

import hashlib
import importlib.util
import os
import re
import shutil
from pathlib import Path
from typing import Any

import pytest

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.\-]*$")
_FAILURE_SUFFIXES = (".actual.png", ".golden.png", ".diff.png")


def pytest_addoption(parser: pytest.Parser) -> None:
    group = parser.getgroup("vkpipe", "vkpipe image regression")
    group.addoption("--vkpipe-update-goldens", action="store_true", default=False,
                    help="write golden/NAME.png for every assert_render whose golden is "
                         "missing or fails (passing goldens are kept as they are)")
    group.addoption("--vkpipe-failure-dir", default=None, metavar="DIR",
                    help="where failing image comparisons write NAME.actual.png, "
                         "NAME.golden.png and NAME.diff.png (default: $VKPIPE_FAILURE_DIR, "
                         "else vkpipe-failures/ under the rootdir)")


def pytest_configure(config: pytest.Config) -> None:
    config._vkpipe_written = []  # type: ignore[attr-defined]
    config._vkpipe_goldens = {}  # type: ignore[attr-defined]  # golden path -> test nodeid
    # --vkpipe-update-goldens: golden path -> (PNG bytes, shown path), written at the run's end
    # unless a name was shared, which is only known once every test has run.
    config._vkpipe_pending = {}  # type: ignore[attr-defined]
    config._vkpipe_shared = []  # type: ignore[attr-defined]  # messages of reused names
    config._vkpipe_unwritten = []  # type: ignore[attr-defined]  # (shown path, OSError text)
    # pytest-xdist: the folder where workers claim golden names (made by the controller in
    # pytest_configure_node; None in one process and on the controller itself).
    workerinput = getattr(config, "workerinput", None)
    registry = workerinput.get("vkpipe_registry") if workerinput is not None else None
    config._vkpipe_registry = Path(registry) if registry else None  # type: ignore[attr-defined]
    config._vkpipe_registry_made = None  # type: ignore[attr-defined]  # controller: to remove
    if not _regressions_installed(config):
        config.pluginmanager.register(_ImageRegressionAlias(), "vkpipe-image-regression-alias")


def _regressions_installed(config: pytest.Config) -> bool:
    return (config.pluginmanager.has_plugin("regressions")
            or importlib.util.find_spec("pytest_regressions") is not None)


@pytest.hookimpl(optionalhook=True)
def pytest_configure_node(node) -> None:
    """pytest-xdist, on the controller: every worker gets the one claim folder."""
    config = node.config
    if config._vkpipe_registry_made is None:
        import tempfile

        config._vkpipe_registry_made = tempfile.mkdtemp(prefix="vkpipe-golden-names-")
    node.workerinput["vkpipe_registry"] = config._vkpipe_registry_made


@pytest.hookimpl(optionalhook=True)
def pytest_testnodedown(node, error) -> None:
    """pytest-xdist, on the controller: take over a finished worker's names and goldens."""
    output = getattr(node, "workeroutput", {}).get("vkpipe")
    if not output:
        return
    config = node.config
    for golden, nodeid in output["claims"].items():
        # Only a claim folder the workers could not share (workers on other machines)
        # lets two workers own one name: found here, after the tests have run.
        owner = config._vkpipe_goldens.setdefault(Path(golden), nodeid)
        if owner != nodeid:
            config._vkpipe_shared.append(f"assert_render golden {_show(config, Path(golden))} is used "
                                         f"by {owner} and by {nodeid} (on two workers)")
    config._vkpipe_shared.extend(output["shared"])
    for golden, (encoded, shown) in output["pending"].items():
        config._vkpipe_pending[Path(golden)] = (encoded, shown)


def pytest_unconfigure(config: pytest.Config) -> None:
    made = getattr(config, "_vkpipe_registry_made", None)
    if made:
        shutil.rmtree(made, ignore_errors=True)


def pytest_sessionfinish(session: pytest.Session) -> None:
    config = session.config
    if getattr(config, "workerinput", None) is not None:
        # An xdist worker: the controller writes (after it has every worker's names).
        config.workeroutput["vkpipe"] = {  # type: ignore[attr-defined]
            "claims": {str(golden): nodeid for golden, nodeid in config._vkpipe_goldens.items()},
            "shared": list(config._vkpipe_shared),
            "pending": {str(golden): [encoded, shown]
                        for golden, (encoded, shown) in config._vkpipe_pending.items()}}
        return
    pending = getattr(config, "_vkpipe_pending", {})
    if config._vkpipe_shared and session.exitstatus == pytest.ExitCode.OK:  # type: ignore[attr-defined]
        # A reuse found by the controller alone (pytest_testnodedown) failed no test.
        session.exitstatus = pytest.ExitCode.TESTS_FAILED
    if not pending or config._vkpipe_shared:  # type: ignore[attr-defined]
        return
    from vkpipe.errors import VkpipeError
    from vkpipe.imageio import write_atomically

    for golden, (encoded, shown) in pending.items():
        try:
            golden.parent.mkdir(parents=True, exist_ok=True)
            write_atomically(golden, lambda handle, data=encoded: handle.write(data))
        except (OSError, VkpipeError) as error:
            config._vkpipe_unwritten.append((shown, str(error)))  # type: ignore[attr-defined]
            continue
        config._vkpipe_written.append(shown)  # type: ignore[attr-defined]
    pending.clear()
    if config._vkpipe_unwritten:  # type: ignore[attr-defined]
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


def pytest_terminal_summary(terminalreporter, config: pytest.Config) -> None:
    written = getattr(config, "_vkpipe_written", [])
    if written:
        terminalreporter.write_sep("-", f"vkpipe: {len(written)} golden image(s) written")
        for path in written:
            terminalreporter.write_line(f"  {path}")
    unwritten = getattr(config, "_vkpipe_unwritten", [])
    if unwritten:
        terminalreporter.write_sep("-", f"vkpipe: {len(unwritten)} golden image(s) could not be "
                                        "written", red=True)
        for path, reason in unwritten:
            terminalreporter.write_line(f"  {path}: {reason}")
    shared = getattr(config, "_vkpipe_shared", [])
    pending = getattr(config, "_vkpipe_pending", {})
    if shared and pending:
        terminalreporter.write_sep("-", f"vkpipe: no golden image written ({len(pending)} to "
                                        "write): a golden name is used more than once", red=True)
        for message in shared:
            terminalreporter.write_line(f"  {message}")
        terminalreporter.write_line("  give each image its own name, then run "
                                    "--vkpipe-update-goldens again")


def failure_dir(config: pytest.Config) -> Path:
    """The folder failing comparisons write to (see the module doc)."""
    chosen = config.getoption("vkpipe_failure_dir") or os.environ.get("VKPIPE_FAILURE_DIR")
    if chosen:
        return Path(chosen).expanduser().resolve()
    return Path(config.rootpath) / "vkpipe-failures"


def _claim(config: pytest.Config, golden: Path, nodeid: str) -> str:
    """Claim the golden ``golden`` for the test ``nodeid``; returns the test that owns it
    (``nodeid`` itself unless another test claimed it first, in this process or, under
    xdist, on another worker)."""
    owner = config._vkpipe_goldens.get(golden)  # type: ignore[attr-defined]
    if owner is not None:
        return owner
    registry = config._vkpipe_registry  # type: ignore[attr-defined]
    if registry is not None:
        owner = _claim_across_workers(registry, golden, nodeid)
        if owner != nodeid:
            return owner
    config._vkpipe_goldens[golden] = nodeid  # type: ignore[attr-defined]
    return nodeid


def _claim_across_workers(registry: Path, golden: Path, nodeid: str) -> str:
    """The first claim of ``golden`` in the shared folder wins: a file with the claimant's
    node id, hard-linked onto the name's entry (a link fails if the entry exists, and the
    entry is complete the moment it appears, unlike a file created and then written)."""
    entry = registry / hashlib.sha256(str(golden).encode()).hexdigest()
    own = registry / f"{entry.name}.{os.getpid()}.{os.urandom(4).hex()}"
    try:
        own.write_text(nodeid, encoding="utf-8")
    except OSError:
        # A worker that cannot reach the folder (on another machine): the controller
        # compares every worker's names at the end instead (pytest_testnodedown).
        return nodeid
    try:
        os.link(own, entry)
        return nodeid
    except FileExistsError:
        return entry.read_text(encoding="utf-8")
    except OSError:                 # no hard links there: left to the controller, as above
        return nodeid
    finally:
        own.unlink(missing_ok=True)


def _show(config: pytest.Config, path: Path) -> str:
    try:
        return str(path.resolve().relative_to(Path(config.rootpath).resolve()))
    except ValueError:
        return str(path)


@pytest.fixture(scope="session")
def vkpipe_renderer():
    """One vkpipe Renderer for the whole test run (validation from $VKPIPE_VALIDATION)."""
    from vkpipe.renderer import Renderer

    with Renderer() as renderer:
        yield renderer
    # After close: destroying the device can produce messages too.
    assert renderer.validation_messages == [], (
        "Vulkan validation messages in vkpipe_renderer:\n" + "\n".join(renderer.validation_messages))


class ImageRegression:
    """The callable behind the ``assert_render`` / ``image_regression`` fixtures."""

    def __init__(self, request: pytest.FixtureRequest) -> None:
        self._request = request
        self._config = request.config
        self.golden_dir = Path(request.path).parent / "golden"
        self._names: set[str] = set()

    def __call__(self, scene_or_image: Any, name: str, *, tolerance: float | None = None,
                 max_fraction: float | None = None, window: int = 0):
        __tracebackhide__ = True
        from vkpipe import compare
        from vkpipe.imageio import read_image

        tolerance = compare.DEFAULT_TOLERANCE if tolerance is None else tolerance
        max_fraction = compare.DEFAULT_MAX_FRACTION if max_fraction is None else max_fraction
        if not isinstance(name, str) or not _NAME.match(name) or name.endswith(".png"):
            raise ValueError(f"assert_render name must be a plain file stem like 'sphere-phong' "
                             f"(letters, digits, _ . -), got {name!r}")
        golden = self.golden_dir / f"{name}.png"
        nodeid = self._request.node.nodeid
        owner = _claim(self._config, golden.resolve(), nodeid)
        if owner != nodeid or name in self._names:
            message = (f"assert_render name {name!r} ({self._show(golden)}) is already used "
                       f"by {'this test' if owner == nodeid else owner}")
            self._config._vkpipe_shared.append(  # type: ignore[attr-defined]
                f"{message} (and by {nodeid})" if owner != nodeid else f"{message} ({nodeid})")
            raise ValueError(f"{message}; each image needs its own name")
        self._names.add(name)
        actual = self._pixels(scene_or_image)
        update = self._config.getoption("vkpipe_update_goldens")
        self._clear_failure_files(name)

        if not golden.exists():
            if update:
                return self._write_golden(golden, actual)
            paths = self._write_failure(name, actual, None, None)
            pytest.fail(f"vkpipe: golden {self._show(golden)} does not exist\n"
                        f"  actual image: {paths['actual']}\n"
                        f"  failure images in {paths['folder']}\n"
                        "  (pytest --vkpipe-update-goldens creates it)", pytrace=False)
        expected = read_image(golden)
        if expected.shape[:2] != actual.shape[:2]:
            if update:
                return self._write_golden(golden, actual)
            paths = self._write_failure(name, actual, expected, None)
            pytest.fail(f"vkpipe: image {name!r} is {compare.size_text(actual)} but golden "
                        f"{self._show(golden)} is {compare.size_text(expected)}\n"
                        f"  failure images in {paths['folder']}\n"
                        "  (pytest --vkpipe-update-goldens rewrites the golden)", pytrace=False)
        result = compare.compare_images(expected, actual, tolerance=tolerance,
                                        max_fraction=max_fraction, window=window, flip=False)
        if result.passed:
            return result
        if update:
            return self._write_golden(golden, actual)
        # FLIP costs a few tens of ms: computed for the report only.
        result = compare.compare_images(expected, actual, tolerance=tolerance,
                                        max_fraction=max_fraction, window=window, flip=True)
        paths = self._write_failure(name, actual, expected, result)
        pytest.fail(f"vkpipe: image {name!r} differs from golden {self._show(golden)}:\n"
                    f"  {result.summary()}\n"
                    f"  diff picture: {paths['diff']}\n"
                    f"  actual image: {paths['actual']}\n"
                    f"  failure images in {paths['folder']}\n"
                    "  (if the change is intended: pytest --vkpipe-update-goldens)", pytrace=False)

    # -- helpers ----------------------------------------------------------------
    def _pixels(self, scene_or_image: Any):
        import numpy as np

        from vkpipe.scene import Scene, load_scene

        if isinstance(scene_or_image, (str, os.PathLike)):
            scene_or_image = load_scene(scene_or_image)
        if isinstance(scene_or_image, Scene):
            renderer = self._request.getfixturevalue("vkpipe_renderer")
            before = len(renderer.validation_messages)
            pixels = renderer.render(scene_or_image)
            new = renderer.validation_messages[before:]
            if new:
                pytest.fail("Vulkan validation messages while rendering:\n" + "\n".join(new),
                            pytrace=False)
            return pixels
        pixels = np.asarray(scene_or_image)
        if pixels.dtype != np.uint8 or pixels.ndim != 3 or pixels.shape[2] not in (3, 4):
            raise TypeError("assert_render takes a vkpipe Scene, a scene file path, or uint8 "
                            f"(H, W, 3|4) pixels; got {type(scene_or_image).__name__} "
                            f"{getattr(pixels, 'dtype', '')} {getattr(pixels, 'shape', '')}")
        return pixels

    def _write_golden(self, golden: Path, pixels) -> None:
        from vkpipe.imageio import encode_png

        # Encoded now: the caller may reuse its array before the test run ends, and an
        # xdist worker hands bytes to the controller.
        self._config._vkpipe_pending[golden] = (  # type: ignore[attr-defined]
            encode_png(pixels), self._show(golden))
        return None

    def _failure_folder(self) -> Path:
        base = failure_dir(self._config)
        try:
            relative = self.golden_dir.resolve().relative_to(Path(self._config.rootpath).resolve())
        except ValueError:
            relative = Path(self.golden_dir.name)
        return base / relative

    def _clear_failure_files(self, name: str) -> None:
        folder = self._failure_folder()
        for suffix in _FAILURE_SUFFIXES:
            try:
                (folder / f"{name}{suffix}").unlink()
            except FileNotFoundError:
                pass

    def _write_failure(self, name: str, actual, expected, result) -> dict[str, Path]:
        from vkpipe import compare
        from vkpipe.imageio import write_png

        folder = self._failure_folder()
        folder.mkdir(parents=True, exist_ok=True)
        paths = {"folder": folder, "actual": folder / f"{name}.actual.png"}
        write_png(paths["actual"], actual)
        if expected is not None:
            paths["golden"] = write_png(folder / f"{name}.golden.png", expected)
        if result is not None:
            picture = compare.diff_picture(expected, actual, result,
                                           labels=(f"golden {name}", "actual"))
            paths["diff"] = write_png(folder / f"{name}.diff.png", picture)
        return paths

    def _show(self, path: Path) -> str:
        return _show(self._config, path)


@pytest.fixture
def assert_render(request: pytest.FixtureRequest) -> ImageRegression:
    """``assert_render(scene_or_image, name, *, tolerance=3, max_fraction=0.001, window=0)``:
    compare with ``golden/NAME.png`` beside the test file (see vkpipe.pytest_plugin)."""
    return ImageRegression(request)


class _ImageRegressionAlias:
    """Registered by pytest_configure only where pytest-regressions is not installed: its
    fixture of the same name has another call style (``image_regression.check(png_bytes)``),
    and whichever plugin registers last would shadow the other."""

    @pytest.fixture
    def image_regression(self, assert_render: ImageRegression) -> ImageRegression:
        """The same as ``assert_render``."""
        return assert_render
