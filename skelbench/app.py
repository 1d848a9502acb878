"""The ``skelbench`` command: the Hydra entry point (with :mod:`skelbench.callbacks`, the only
modules that import Hydra).

``skelbench`` composes ``conf/config.yaml`` with the command-line overrides and runs one job;
``skelbench -m method=a,b,c ...`` sweeps.  A job:

1. builds the shape, its skeletal mesh (disk cache shared by all jobs), the stick figure and
   weights, and the pose;
2. skips itself when ``<results_dir>/rows/<key>.json`` already holds an ``ok`` row (resume);
3. runs the method and writes one row (atomically) to ``<results_dir>/rows/`` and as ``row.json``
   to its own output folder, with the deformed mesh (PLY with |f| per vertex) beside it.

In a sweep a failing job becomes a ``failed`` row and the sweep goes on.  In a single run a
:class:`~skelbench.errors.SkelbenchError` is one line on stderr and exit status 2.
"""
from __future__ import annotations

import errno
import json
import logging
import os
import signal
import sys
import time
import traceback
from pathlib import Path

import hydra
import numpy as np
from hydra.core.hydra_config import HydraConfig
from hydra.types import RunMode
from hydra.utils import instantiate
from omegaconf import DictConfig, OmegaConf

from . import records, threads
from .errors import ConfigError, SkelbenchError
from .mesh import Mesh
from .method import Method, Setup
from .metrics import epsilon_stats, self_intersection_pairs, self_intersection_report, self_intersections
from .rig import Pose, build_figure, check_rig
from .run import deform_and_measure
from .skeleton import extract_skeleton
from .skeleton_deformer import SSD, SkeletonDeformer
from .skinning import setup_weights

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


def _instantiate(node: DictConfig, what: str):
    _check_targets(node, what)
    try:
        return instantiate(node)
    except SkelbenchError:
        raise
    except Exception as e:  # Hydra wraps the target's exception in InstantiationException
        cause = e.__cause__ or e.__context__
        if isinstance(cause, SkelbenchError):
            raise cause from None
        raise ConfigError(f"could not build {what} from config: {cause or e}") from None


def build_shape(cfg: DictConfig) -> Mesh:
    """Instantiate ``cfg.shape`` (whitelisted ``_target_``) into a validated :class:`Mesh`."""
    mesh = _instantiate(cfg.shape, "shape")
    if not isinstance(mesh, Mesh):
        raise ConfigError(f"shape target {cfg.shape._target_} returned {type(mesh).__name__}, not a Mesh")
    return mesh


def build_skeleton_deformer(cfg: DictConfig) -> SkeletonDeformer:
    """Instantiate ``cfg.skeleton_deformer`` (default the paper's SSD when the config has none)."""
    node = cfg.get("skeleton_deformer")
    if node is None:
        return SSD()
    d = _instantiate(node, "skeleton_deformer")
    if not isinstance(d, SkeletonDeformer):
        raise ConfigError(f"skeleton_deformer target {node._target_} is not a skelbench.skeleton_deformer.SkeletonDeformer")
    return d


def _deformer_tag(names: dict) -> str:
    return "" if names["skeleton_deformer"] == "ssd" else f" [{names['skeleton_deformer']} skeleton]"


def build_method(cfg: DictConfig) -> Method:
    """Instantiate ``cfg.method`` into a :class:`~skelbench.method.Method`."""
    m = _instantiate(cfg.method, "method")
    if not isinstance(m, Method):
        raise ConfigError(f"method target {cfg.method._target_} is not a skelbench.method.Method")
    return m


def choice(group: str, default: str = "") -> str:
    """The config-group choice of this run (e.g. the shape's name), or ``default`` outside Hydra."""
    try:
        return str(HydraConfig.get().runtime.choices.get(group, default))
    except ValueError:
        return default


def _skeleton(cfg: DictConfig, mesh: Mesh):
    params = OmegaConf.to_container(cfg.skeleton, resolve=True)
    cache = cfg.cache_dir if cfg.get("cache_dir") else True
    return extract_skeleton(mesh, cache=cache, **params)


def _spec(cfg: DictConfig) -> dict:
    """Everything that determines a job's result (the key of its row)."""
    keys = ("shape", "skeleton", "rig", "pose", "method", "skeleton_deformer")
    spec = {k: OmegaConf.to_container(cfg[k], resolve=True) for k in keys if cfg.get(k) is not None}
    dss = cfg.get("dss")
    if dss is not None and dss.get("enabled"):
        spec["dss"] = OmegaConf.to_container(dss, resolve=True)
    return spec


# ---------------------------------------------------------------------------- tasks
def run_skeleton(cfg: DictConfig) -> dict:
    """Extract the skeleton of ``cfg.shape`` and measure ε of the rest mesh against it."""
    t0 = time.perf_counter()
    mesh = build_shape(cfg)
    t_shape = time.perf_counter() - t0
    skel = _skeleton(cfg, mesh)
    t1 = time.perf_counter()
    eps = epsilon_stats(mesh.V, skel.centers, skel.radii)
    t_eps = time.perf_counter() - t1
    t2 = time.perf_counter()
    n_si = self_intersections(mesh.V, mesh.F)
    t_si = time.perf_counter() - t2
    return {
        "shape": choice("shape", "shape"), "vertices": mesh.n_vertices, "triangles": mesh.n_faces,
        "bbox_diagonal": mesh.bbox_diagonal, **eps, "self_intersections": n_si,
        "poles_invalid": skel.info.get("n_invalid", 0), "skeleton_from_cache": skel.info.get("from_cache", False),
        "t_shape_s": t_shape, "t_skeleton_s": skel.info.get("t_total_s", 0.0),
        "t_delaunay_s": skel.info.get("t_delaunay_s", 0.0), "t_epsilon_s": t_eps, "t_self_intersections_s": t_si,
        "skeleton": OmegaConf.to_container(cfg.skeleton, resolve=True), **records.provenance(),
    }


def _print_skeleton(row: dict) -> None:
    cached = " (from cache; extraction time of the cached run)" if row["skeleton_from_cache"] else ""
    print("\n".join([
        f"shape            {row['shape']}: {row['vertices']} vertices, {row['triangles']} triangles",
        f"skeleton         {row['t_skeleton_s']:.3f} s (Delaunay {row['t_delaunay_s']:.3f} s){cached}",
        f"poles invalid    {row['poles_invalid']}",
        f"eps = sum|f|     {row['eps']:.3e}   (signed {row['eps_signed']:.3e}, max {row['eps_max']:.3e}, "
        f"eps/diag {row['eps_rel']:.3e})   [{row['t_epsilon_s']:.3f} s]",
        f"self-intersect.  {row['self_intersections']} face pairs   [{row['t_self_intersections_s']:.3f} s]",
    ]))


FAULTS = ("raise", "kill", "exit", "nospace")


def _inject_fault(method: str, stage: str) -> None:
    """Fault injection for the reliability tests: ``SKELBENCH_FAULT=<kind>:<method>[:<stage>]`` makes
    the jobs of that method raise, be killed by SIGKILL, exit the worker process abruptly
    (a crashed joblib worker), or meet a full disk when writing (``nospace``, stage ``write``).
    Unset in normal use; documented in README's reliability section."""
    spec = os.environ.get("SKELBENCH_FAULT", "")
    if not spec:
        return
    kind, _, rest = spec.partition(":")
    target, _, at = rest.partition(":")
    if kind not in FAULTS or target != method or (at or ("write" if kind == "nospace" else "run")) != stage:
        return
    if kind == "raise":
        raise RuntimeError(f"injected fault in {method}")
    if kind == "kill":
        os.kill(os.getpid(), signal.SIGKILL)
    if kind == "exit":
        os._exit(70)
    raise OSError(errno.ENOSPC, f"No space left on device (injected for {method})")


def job_threads(cfg: DictConfig) -> int | None:
    """Threads for this job: ``cfg.threads`` when set; under the joblib launcher with several jobs
    side by side, ``cores // n_jobs``; else None (every core)."""
    if cfg.get("threads") is not None:
        return int(cfg.threads)
    try:
        launcher = HydraConfig.get().launcher
    except ValueError:
        return None
    if "joblib" in str(launcher.get("_target_", "")).lower():
        n_jobs = launcher.get("n_jobs", -1)
        return threads.per_job(n_jobs) if n_jobs != 1 else None
    return None


def run_deform(cfg: DictConfig) -> dict:
    """One deformation job (see the module docstring); returns its row."""
    threads.set_threads(job_threads(cfg))
    spec = _spec(cfg)
    key = records.job_key(spec)
    names = {"method": choice("method", "method"), "shape": choice("shape", "shape"),
             "pose": choice("pose", "pose"), "rig": choice("rig", "rig"),
             "skeleton_deformer": choice("skeleton_deformer", "ssd")}
    results_dir = Path(cfg.results_dir)
    done = records.finished(results_dir, key)
    if done is not None:
        print(f"{names['method']:>20s} on {names['shape']} / {names['pose']}{_deformer_tag(names)}: done before (key {key}), skipped")
        _copy_row(done)
        return done
    base = {**names, "key": key, "params": json.dumps(spec["method"], sort_keys=True), **records.provenance()}
    dss, extra = None, {}
    try:
        mesh = build_shape(cfg)
        if "dss" in spec:  # deform the control mesh; the detail comes back as displacements
            from .dss import encode, encoding_error

            t0 = time.perf_counter()
            dss = encode(mesh, target_faces=spec["dss"]["target_faces"], levels=spec["dss"]["levels"],
                         max_hit=spec["dss"]["max_hit"])
            extra = {"dss_control_faces": dss.control.n_faces, "dss_fine_faces": len(dss.faces),
                     "t_dss_encode_s": time.perf_counter() - t0,
                     **{f"dss_{k}": v for k, v in encoding_error(dss, mesh).items()}}
            mesh = dss.control
        t0 = time.perf_counter()
        skel = _skeleton(cfg, mesh)
        t_skel = skel.info.get("t_total_s", time.perf_counter() - t0)
        rig = build_figure(mesh.V, **OmegaConf.to_container(cfg.rig.figure, resolve=True))
        W_mesh, W_skel = setup_weights(mesh.V, mesh.F, skel.centers, rig, **OmegaConf.to_container(cfg.rig.weights, resolve=True))
        check_rig(mesh, rig, W_mesh)
        pose = Pose.from_spec(rig, OmegaConf.to_container(cfg.pose, resolve=True))
        method = build_method(cfg)
        _inject_fault(names["method"], "run")
        setup = Setup(mesh, skel, rig, W_mesh, W_skel, build_skeleton_deformer(cfg))
        out = deform_and_measure(setup, method, pose, rest_pairs=self_intersection_pairs(mesh.V, mesh.F))
        if dss is not None:
            t0 = time.perf_counter()
            fine = dss.decode(out["V"])
            extra["t_dss_decode_s"] = time.perf_counter() - t0
            rest = dss.decode()
            rep = self_intersection_report(fine, dss.faces, self_intersection_pairs(rest, dss.faces))
            extra.update({f"dss_fine_{k}": v for k, v in rep.items()})
            out["fine"], out["fine_faces"] = fine, dss.faces
    except Exception as e:  # noqa: BLE001 - every failure becomes a recorded row
        row = records.ordered({**base, "status": "failed", "error": f"{type(e).__name__}: {e}"})
        log.debug("job failed", exc_info=True)
        try:
            _write_row(results_dir, key, row)
            _write_traceback(traceback.format_exc())
        except OSError as w:  # a full or read-only results folder: say so, keep the original error
            log.error("could not record the failed row in %s (%s)", results_dir, w)
        raise
    row = records.ordered({**base, **out["row"], **extra, "status": "ok", "error": "", "vertices": mesh.n_vertices,
                           "triangles": mesh.n_faces, "bbox_diagonal": mesh.bbox_diagonal, "t_skeleton_s": t_skel,
                           "dss": dss is not None, "threads": json.dumps(threads.report(), sort_keys=True)})
    try:
        _inject_fault(names["method"], "write")
        _save_meshes(results_dir, key, mesh, out)
        _write_row(results_dir, key, row)
    except OSError as e:  # a full or read-only folder: try to leave a failed row, then fail the job
        failed = records.ordered({**base, "status": "failed", "error": f"{type(e).__name__}: {e}"})
        try:
            _write_row(results_dir, key, failed)
        except OSError as w:
            log.error("could not record the failed row in %s (%s)", results_dir, w)
        raise
    print(f"{names['method']:>20s} on {names['shape']} / {names['pose']}{_deformer_tag(names)}: eps {row['eps']:.4g}  "
          f"self-intersections {row['self_intersections']} (new {row['self_intersections_new']})  "
          f"precompute {row['t_precompute_s']:.3f} s  deform {row['t_deform_s']:.3f} s")
    return row


def _output_dir() -> Path | None:
    try:
        return Path(HydraConfig.get().runtime.output_dir)
    except ValueError:
        return None


def _write_row(results_dir: Path, key: str, row: dict) -> None:
    records.write_json_atomic(records.row_path(results_dir, key), row)
    _copy_row(row)


def _copy_row(row: dict) -> None:
    out = _output_dir()
    if out is not None:
        records.write_json_atomic(out / "row.json", row)


def _write_traceback(text: str) -> None:
    out = _output_dir()
    if out is not None:
        (out / "traceback.txt").write_text(text)


def _save_meshes(results_dir: Path, key: str, mesh: Mesh, out: dict) -> None:
    """The deformed mesh as PLY with |f| per vertex, and the arrays the report draws."""
    import igl

    d = results_dir / "meshes"
    d.mkdir(parents=True, exist_ok=True)
    absf = np.abs(out["f"])[:, None]
    igl.writePLY(str(d / f"{key}.ply"), np.ascontiguousarray(out["V"]), np.ascontiguousarray(mesh.F),
                 VD=np.ascontiguousarray(absf), VDheader=["abs_f"])
    np.savez_compressed(d / f"{key}.npz", V=out["V"], Sd=out["Sd"], f=out["f"], F=mesh.F, V0=mesh.V,
                        S0=out["S0"])
    if "fine" in out:  # the detailed DSS surface
        igl.writePLY(str(d / f"{key}_fine.ply"), np.ascontiguousarray(out["fine"]), np.ascontiguousarray(out["fine_faces"]))
    hist = out["info"].get("evolution")
    if hist:
        records.write_json_atomic(results_dir / "history" / f"{key}.json", hist)


TASKS = {"skeleton": run_skeleton, "deform": run_deform}


def _run(cfg: DictConfig) -> dict:
    if cfg.task not in TASKS:
        raise ConfigError(f"unknown task {cfg.task!r}; use one of {', '.join(TASKS)}")
    row = TASKS[cfg.task](cfg)
    if cfg.task == "skeleton":  # the deform task prints its line and writes its row itself
        _print_skeleton(row)
        _copy_row(row)
    return row


def _multirun() -> bool:
    try:
        return HydraConfig.get().mode == RunMode.MULTIRUN
    except ValueError:
        return False


@hydra.main(version_base="1.3", config_path=CONF_DIR, config_name="config")
def _hydra_main(cfg: DictConfig) -> None:
    try:
        _run(cfg)
    except Exception as e:  # noqa: BLE001
        msg = str(e) if isinstance(e, SkelbenchError) else f"{type(e).__name__}: {e}"
        if _multirun():  # the failed row is written; the sweep goes on
            print(f"skelbench: job failed: {msg}", file=sys.stderr)
            return
        print(f"skelbench: error: {msg}", file=sys.stderr)
        sys.exit(2 if isinstance(e, SkelbenchError) else 1)


GROUPS = ("shape", "skeleton", "rig", "pose", "method", "experiment", "dss", "skeleton_deformer")


def check_choices(argv: list[str]) -> None:
    """Refuse ``group=name`` overrides naming no ``conf/<group>/<name>.yaml`` with one line (Hydra's own
    message is a page); sweep lists (``a,b,c``) are checked item by item."""
    for arg in argv:
        group, sep, value = arg.partition("=")
        group = group.lstrip("+~")
        if not sep or group not in GROUPS or value in ("", "null") or "(" in value:
            continue
        known = sorted(p.stem for p in (Path(CONF_DIR) / group).glob("*.yaml"))
        for name in value.split(","):
            if name.strip() not in known:
                raise ConfigError(f"unknown {group} {name.strip()!r}; choose one of {', '.join(known)} (conf/{group}/)")


def main() -> None:
    """Console-script entry point."""
    try:
        check_choices(sys.argv[1:])
    except ConfigError as e:
        print(f"skelbench: error: {e}", file=sys.stderr)
        sys.exit(2)
    _hydra_main()


if __name__ == "__main__":
    main()
