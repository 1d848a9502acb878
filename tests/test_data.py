"""The data registry: every entry present and verified; clear errors when missing or corrupt."""
from __future__ import annotations

import os
import shutil

import pytest

from conftest import requires_data
from skelbench import DataError
from skelbench import data


@requires_data
@pytest.mark.parametrize("name", sorted(n for n, e in data.REGISTRY.items() if n != "armadillo_stanford"))
def test_entry_is_present_and_verified(name):
    p = data.fetch(name)
    assert p.exists() and p.name == os.path.basename(data.REGISTRY[name].filename)


def test_every_entry_has_a_public_source_and_a_hash():
    for e in data.ENTRIES:
        assert e.url.startswith(("https://", "http://")), e.name
        assert len(e.sha256) == 64 and int(e.sha256, 16) >= 0, e.name


def test_registry_has_the_armadillo_and_the_stanford_original():
    assert data.REGISTRY["armadillo"].filename == "armadillo_43243v_libigl.obj.gz"
    assert "graphics.stanford.edu" in data.REGISTRY["armadillo_stanford"].url


def test_unknown_entry():
    with pytest.raises(DataError, match="unknown registry entry 'nope'"):
        data.fetch("nope")


def test_missing_entry_offline_says_where_to_put_it(tmp_path, monkeypatch):
    monkeypatch.setenv("SKELBENCH_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("SKELBENCH_OFFLINE", "1")
    with pytest.raises(DataError) as e:
        data.fetch("homer")
    msg = str(e.value)
    assert "not in" in msg and str(tmp_path / "homer.obj") in msg and "github.com" in msg and "SKELBENCH_DATA_DIR" in msg


@requires_data
def test_wrong_hash_is_refused(tmp_path, monkeypatch):
    shutil.copy(data.fetch("homer"), tmp_path / "homer.obj")
    with open(tmp_path / "homer.obj", "a") as f:
        f.write("# tampered\n")
    monkeypatch.setenv("SKELBENCH_DATA_DIR", str(tmp_path))
    with pytest.raises(DataError, match="has sha256 .* expected"):
        data.fetch("homer")


@requires_data
def test_side_files_are_not_meshes():
    with pytest.raises(DataError, match="not a mesh"):
        data.load("elephant_tgf")
