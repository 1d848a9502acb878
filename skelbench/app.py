"""The ``skelbench`` command: the Hydra entry point (the only module that imports Hydra).

``skelbench`` composes ``conf/config.yaml`` with the command-line overrides and runs the task.
Every :class:`~skelbench.errors.SkelbenchError` becomes one line on stderr and exit status 2.
"""
from __future__ import annotations

import json
import logging
import platform
import sys
import time
from pathlib import Path

import hydra
from hydra.core.hydra_config import HydraConfig
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from .errors import ConfigError, SkelbenchError
from .mesh import Mesh
from .metrics import epsilon_stats, self_intersections
from .skeleton import extract_skeleton

log = logging.getLogger("skelbench")

#: ``_target_`` values must live in these packages (a config cannot run arbitrary code).
ALLOWED_TARGETS = ("skelbench.", "methods.")
CONF_DIR = str(Path(__file__).resolve().parent.parent / "conf")


def _check_targets(node, where: str = "") -> None:
    if isinstance(node, DictConfig):
        t = node.get("_target_")
        if t is not None and not str(t).startswith(ALLOWED_TARGETS):
            raise ConfigError(f"config {where or 'root'} has _target_ {t!r}; only {', '.join(ALLOWED_TARGETS)}* are allowed")
        for k in node.keys():
            if not str(k).startswith("_"):
                _check_targets(node[k], f"{where}.{k}" if where else str(k))


def build_shape(cfg: DictConfig) -> Mesh:
    """Instantiate ``cfg.shape`` (whitelisted ``_target_``) into a validated :class:`Mesh`."""
    _check_targets(cfg.shape, "shape")
    try:
        mesh = instantiate(cfg.shape)
    except SkelbenchError:
        raise
    except Exception as e:  # Hydra wraps the target's exception in InstantiationException
        cause = e.__cause__ or e.__context__
        if isinstance(cause, SkelbenchError):
            raise cause from None
        raise ConfigError(f"could not build shape from config ({e})") from None
    if not isinstance(mesh, Mesh):
        raise ConfigError(f"shape target {cfg.shape._target_} returned {type(mesh).__name__}, not a Mesh")
    return mesh


def shape_name(cfg: DictConfig) -> str:
    try:
        return str(HydraConfig.get().runtime.choices.get("shape", "shape"))
    except ValueError:  # outside a Hydra run
        return "shape"


def run_skeleton(cfg: DictConfig) -> dict:
    """Extract the skeleton of ``cfg.shape`` and measure ε of the rest mesh against it."""
    t0 = time.perf_counter()
    mesh = build_shape(cfg)
    t_shape = time.perf_counter() - t0
    params = OmegaConf.to_container(cfg.skeleton, resolve=True)
    cache = cfg.cache_dir if cfg.get("cache_dir") else True
    skel = extract_skeleton(mesh, cache=cache, **params)
    t1 = time.perf_counter()
    eps = epsilon_stats(mesh.V, skel.centers, skel.radii)
    t_eps = time.perf_counter() - t1
    t2 = time.perf_counter()
    n_si = self_intersections(mesh.V, mesh.F)
    t_si = time.perf_counter() - t2
    return {
        "shape": shape_name(cfg), "vertices": mesh.n_vertices, "triangles": mesh.n_faces,
        "bbox_diagonal": mesh.bbox_diagonal, **eps, "self_intersections": n_si,
        "poles_invalid": skel.info.get("n_invalid", 0), "skeleton_from_cache": skel.info.get("from_cache", False),
        "t_shape_s": t_shape, "t_skeleton_s": skel.info.get("t_total_s", 0.0),
        "t_delaunay_s": skel.info.get("t_delaunay_s", 0.0), "t_epsilon_s": t_eps, "t_self_intersections_s": t_si,
        "skeleton": params, "machine": platform.node(), "python": platform.python_version(),
    }


def _print_skeleton(row: dict) -> None:
    cached = " (from cache; extraction time of the cached run)" if row["skeleton_from_cache"] else ""
    lines = [
        f"shape            {row['shape']}: {row['vertices']} vertices, {row['triangles']} triangles",
        f"skeleton         {row['t_skeleton_s']:.3f} s (Delaunay {row['t_delaunay_s']:.3f} s){cached}",
        f"poles invalid    {row['poles_invalid']}",
        f"eps = sum|f|     {row['eps']:.3e}   (signed {row['eps_signed']:.3e}, max {row['eps_max']:.3e}, "
        f"eps/diag {row['eps_rel']:.3e})   [{row['t_epsilon_s']:.3f} s]",
        f"self-intersect.  {row['self_intersections']} face pairs   [{row['t_self_intersections_s']:.3f} s]",
    ]
    print("\n".join(lines))


TASKS = {"skeleton": (run_skeleton, _print_skeleton)}


def _run(cfg: DictConfig) -> dict:
    if cfg.task not in TASKS:
        raise ConfigError(f"unknown task {cfg.task!r}; use one of {', '.join(TASKS)}")
    fn, show = TASKS[cfg.task]
    row = fn(cfg)
    show(row)
    try:
        out = Path(HydraConfig.get().runtime.output_dir)
        tmp = out / "row.json.tmp"
        tmp.write_text(json.dumps(row, indent=1, default=str))
        tmp.replace(out / "row.json")
    except ValueError:
        pass
    return row


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    try:
        _run(cfg)
    except SkelbenchError as e:
        log.debug("run failed", exc_info=True)
        print(f"skelbench: error: {e}", file=sys.stderr)
        sys.exit(2)


def main() -> None:
    """Console-script entry point."""
    _hydra_main()


if __name__ == "__main__":
    main()
