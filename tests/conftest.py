"""Shared fixtures.  The data registry reads ``$SKELBENCH_DATA_DIR`` (default: the project's
``../shared/meshes``); the skeleton cache goes to a per-session temporary folder; nothing is
downloaded (``SKELBENCH_OFFLINE=1``)."""
from __future__ import annotations

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
os.environ.setdefault("SKELBENCH_DATA_DIR", str((ROOT.parent / "shared" / "meshes").resolve()))
os.environ["SKELBENCH_OFFLINE"] = "1"


@pytest.fixture(scope="session", autouse=True)
def _session_cache(tmp_path_factory):
    d = tmp_path_factory.mktemp("skelbench-cache")
    old = os.environ.get("SKELBENCH_CACHE_DIR")
    os.environ["SKELBENCH_CACHE_DIR"] = str(d)
    yield d
    if old is None:
        os.environ.pop("SKELBENCH_CACHE_DIR", None)
    else:
        os.environ["SKELBENCH_CACHE_DIR"] = old


@pytest.fixture(scope="session")
def fig13():
    from skelbench.geometry.shapes import ellipsoid_fig13

    return ellipsoid_fig13()


@pytest.fixture(scope="session")
def fig13_skel(fig13):
    from skelbench import extract_skeleton

    return extract_skeleton(fig13)


def have_data() -> bool:
    from skelbench.geometry.data import data_dir

    return (data_dir() / "homer.obj").exists()


#: why a test that needs the registry meshes or rigs is skipped, and the remedy
NO_DATA = ("the registry meshes are not in $SKELBENCH_DATA_DIR: point it at a folder that holds them, or run once "
           "without SKELBENCH_OFFLINE=1 so they download there (docs/data.md)")

requires_data = pytest.mark.skipif(not have_data(), reason=NO_DATA)


@pytest.fixture(scope="session")
def small_setup():
    """The 800-vertex ellipsoid with its skeleton, the two-bone figure and logistic weights
    (the job's own assembly: :func:`skelbench.build_setup`)."""
    import skelbench
    from helpers import small_shape

    return skelbench.build_setup(shape=small_shape(), rig="auto")


@pytest.fixture(scope="session")
def fig13_setup():
    """The Fig. 13 case's setup (19.6K ellipsoid, two-bone figure, logistic weights)."""
    import skelbench

    return skelbench.build_setup(shape="ellipsoid_fig13", rig="auto")
