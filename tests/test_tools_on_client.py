"""``vkpipe bench`` and ``vkpipe study`` on a Dask client (a LocalCluster of 2 workers):
the same files as the serial run, apart from what is timed.

Quick runs at tiny sizes; the serial run is the reference (the same code on this
process's Renderer), compared file by file.
"""
from __future__ import annotations

import csv
from pathlib import Path

import pytest

from batch_scenes import message_on_every_render
from vkpipe.tools import accuracy, studies

ROOT = Path(__file__).resolve().parent.parent
BENCH_SCENES = [str(ROOT / "examples" / "sphere.toml"), str(ROOT / "examples" / "flag.toml")]
STUDIES = ["normals", "culling", "faceting"]      # faceting has a timing column


def timing(column: str) -> bool:
    return column.endswith("_ms") or column.startswith("ms_")


def rows_without_timing(path: Path) -> tuple[list[str], list[list[str]]]:
    with open(path, newline="") as handle:
        table = list(csv.reader(handle))
    header, rows = table[0], table[1:]
    keep = [i for i, column in enumerate(header) if not timing(column)]
    return [header[i] for i in keep], [[row[i] for i in keep] for row in rows]


def timing_columns(path: Path) -> list[str]:
    with open(path, newline="") as handle:
        return [column for column in next(csv.reader(handle)) if timing(column)]


def ran_on_workers(client) -> set[str]:
    """The prefixes of the task keys the cluster's scheduler has seen (it runs in this
    process for a LocalCluster): the tools' tasks really went to the workers."""
    return set(client.cluster.scheduler.task_prefixes)


@pytest.fixture(scope="module")
def client():
    from vkpipe.batch import open_client

    with open_client(jobs=2) as opened:
        yield opened


def test_bench_on_a_client_writes_the_serial_rows(client, tmp_path):
    options = {"quick": True, "frames": 1, "width": 40, "height": 30, "echo": lambda line: None}
    serial = accuracy.run(BENCH_SCENES, str(tmp_path / "serial"), **options)
    spread = accuracy.run(BENCH_SCENES, str(tmp_path / "client"), client=client, **options)
    assert len(serial["rows"]) == len(spread["rows"]) > 0
    for name in ("sphere", "flag"):
        serial_csv, client_csv = tmp_path / "serial" / f"{name}.csv", tmp_path / "client" / f"{name}.csv"
        assert timing_columns(serial_csv) == ["gpu_ms", "frame_ms"]
        assert rows_without_timing(serial_csv) == rows_without_timing(client_csv)
        assert (tmp_path / "client" / f"{name}.png").stat().st_size > 0
    # No timing in the Pareto proof without --versus: the same summary byte for byte.
    assert (tmp_path / "serial" / "summary.md").read_bytes() == (tmp_path / "client" / "summary.md").read_bytes()
    assert serial["proof"] == spread["proof"]
    assert "vkpipe-bench" in ran_on_workers(client)


def test_study_on_a_client_writes_the_serial_files(client, tmp_path):
    serial = studies.run(STUDIES, tmp_path / "serial", quick=True, size=24)
    spread = studies.run(STUDIES, tmp_path / "client", quick=True, size=24, client=client)
    assert list(serial) == list(spread) == STUDIES
    assert [serial[name]["headline"] for name in STUDIES if name != "faceting"] == \
           [spread[name]["headline"] for name in STUDIES if name != "faceting"]
    names = sorted(p.name for p in (tmp_path / "serial").iterdir())
    assert names == sorted(p.name for p in (tmp_path / "client").iterdir()) == \
           sorted(f"{name}{suffix}" for name in STUDIES for suffix in (".csv", ".png"))
    for name in STUDIES:
        serial_csv, client_csv = tmp_path / "serial" / f"{name}.csv", tmp_path / "client" / f"{name}.csv"
        assert rows_without_timing(serial_csv) == rows_without_timing(client_csv)
        if not timing_columns(serial_csv):
            # Nothing timed: the CSV and the chart are the serial run's, byte for byte.
            assert serial_csv.read_bytes() == client_csv.read_bytes()
            assert (tmp_path / "serial" / f"{name}.png").read_bytes() == \
                   (tmp_path / "client" / f"{name}.png").read_bytes()
    assert timing_columns(tmp_path / "serial" / "faceting.csv") == ["ms_per_frame"]
    assert "vkpipe-study" in ran_on_workers(client)


def test_an_error_in_a_task_reaches_the_caller_as_itself(client):
    from vkpipe.errors import SceneError
    from vkpipe.scene import parse_scene
    from vkpipe.tools.on_client import run_in_order

    results = run_in_order(client, parse_scene, [("[image]\nwidth = 8\nheight = 8\n",), ("[image\n",)],
                           label="test")
    assert next(results).image.width == 8           # the first task's Scene, made on a worker
    with pytest.raises(SceneError):
        next(results)


def test_a_validation_message_on_a_worker_fails_bench_and_study(client, tmp_path):
    from vkpipe.errors import VkpipeError

    client.run(message_on_every_render, True, "a message from the tools test")
    try:
        with pytest.raises(VkpipeError, match="Vulkan validation message"):
            studies.run(["normals"], tmp_path / "study", quick=True, size=24, client=client)
        with pytest.raises(VkpipeError, match="Vulkan validation message"):
            accuracy.run(BENCH_SCENES[:1], str(tmp_path / "bench"), quick=True, frames=1, width=24, height=18,
                         client=client, echo=lambda line: None)
    finally:
        client.run(message_on_every_render, False)
    assert not (tmp_path / "study" / "normals.csv").exists()
    studies.run(["normals"], tmp_path / "again", quick=True, size=24, client=client)   # unpatched: fine
