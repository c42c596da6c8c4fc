"""The AOVs are defined once (vkpipe/aovs.py) and every reader takes them from there:
the AOV pass, the output files, the EXR writer and the reference."""
from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from vkpipe import aov_pass, aovs, exr, outputs
from vkpipe.reference import layers as reference_layers
from vkpipe.scene import load_scene

SCENES = Path(__file__).resolve().parent / "scenes"


def test_the_definitions_are_the_contract():
    """Written out here from the contract: name, dtype, shape after (H, W), empty value."""
    expected = {"depth": (np.float32, (), np.inf), "normal": (np.float32, (3,), 0.0),
                "id": (np.int32, (), -1), "uv": (np.float32, (2,), 0.0)}
    assert aovs.AOV_NAMES == ("depth", "normal", "id", "uv")
    for name, (dtype, shape, empty) in expected.items():
        aov = aovs.AOVS[name]
        layer = aov.empty_layer(3, 5)
        assert layer.dtype == dtype and layer.shape == (3, 5) + shape and np.all(layer == empty), name
        assert len(aov.exr_channels) == aov.channels, name
    assert aovs.EXACT_AOVS == {"depth", "normal", "uv"}


def test_every_reader_takes_the_one_definition():
    assert outputs.AOV_NAMES is aovs.AOV_NAMES
    assert aov_pass.AOV_NAMES is aovs.AOV_NAMES and aov_pass.EXACT_AOVS is aovs.EXACT_AOVS
    assert reference_layers.AOV_NAMES is aovs.AOV_NAMES
    assert exr.CHANNELS == {name: aov.exr_channels for name, aov in aovs.AOVS.items()}


def test_an_unknown_name_is_one_line_naming_the_valid_ones():
    assert aovs.check_aovs(["uv", "depth", "uv"]) == ("uv", "depth")
    assert aovs.check_aovs("id") == ("id",)
    for bad in (["depth", "albedo"], [["depth"]]):
        with pytest.raises(ValueError) as error:
            aovs.check_aovs(bad)
        assert all(name in str(error.value) for name in aovs.AOV_NAMES) and "\n" not in str(error.value)


def test_an_empty_frame_is_every_aov_empty_in_the_raster_and_the_reference(renderer):
    scene = load_scene(SCENES / "sphere.toml")
    away = dataclasses.replace(scene.objects[0], translate=(0.0, 0.0, 40.0))      # behind the camera
    scene = dataclasses.replace(scene, objects=(away,),
                                image=dataclasses.replace(scene.image, width=16, height=12))
    raster = renderer.render_layers(scene, aovs.AOV_NAMES, exact=False)
    traced = reference_layers.reference_aovs(scene, aovs.AOV_NAMES)
    for name, aov in aovs.AOVS.items():
        empty = aov.empty_layer(12, 16)
        for layers in (raster, traced):
            assert layers[name].dtype == empty.dtype and np.array_equal(layers[name], empty), name
