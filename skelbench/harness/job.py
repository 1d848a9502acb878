"""One job, composed once: configs → setup → method → pose → measured row.  No Hydra.

    import skelbench
    res = skelbench.run(shape="ellipsoid_fig13", method="variational", pose="bend30")
    res.row["eps"], res.V                       # the command line's row; the deformed mesh

Every argument is a config name (``conf/<group>/<name>.yaml``, read by
:mod:`skelbench.harness.config`), a config dict, or an object already built (a
:class:`~skelbench.geometry.mesh.Mesh`, :class:`~skelbench.rigging.rig.Rig`,
:class:`~skelbench.rigging.rig.Pose`, :class:`~skelbench.method.Method`, skeleton deformer);
what is left out takes the root config's default (``conf/config.yaml``).  The command line
(:mod:`skelbench.harness.app`) turns its composed config into exactly these arguments, so a job
run from Python and from the command line has the same specification, the same key and the same
row (apart from times, host and timestamp).

A job:

1. :meth:`Job.prepare` — the shape (and its DSS encoding under ``dss``), the skeletal mesh
   (disk cache), the stick figure and its weights (checked against the mesh), the skeleton
   deformer and the rest pose's self-intersections: a :class:`Prepared` setup, kept in memory
   for the next job with the same inputs (a sweep over methods builds it once);
2. :meth:`Job.run` — the skeleton deformer's precompute and S^d, the method's precompute and
   deform, and the metrics (:func:`skelbench.evaluation.metrics.score`), each timed in steady
   state (:mod:`skelbench.harness.timing`: the first call apart, then the median of
   ``repeats``), and the row.

The key (:attr:`Job.key`) hashes the specification and a fingerprint of the code that
determines the result (:func:`code_fingerprint`), so editing a method's module gives its rows a
new key.
"""
from __future__ import annotations

import gc
import hashlib
import importlib.util
import inspect
import json
import logging
import sys
import time
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path

import numpy as np

from skelbench.errors import ConfigError, SkelbenchError
from skelbench.geometry.intersections import self_intersection_pairs, self_intersection_report
from skelbench.geometry.mesh import Mesh
from skelbench.harness import config, records
from skelbench.harness.timing import check_timing, measure
from skelbench.method import Method, Setup
from skelbench.rigging.rig import Pose, Rig, build_figure, check_rig
from skelbench.rigging.skeleton_deformer import SkeletonDeformer
from skelbench.rigging.skinning import setup_weights
from skelbench.skeleton.skeletal_mesh import extract_skeleton

log = logging.getLogger(__name__)

#: the groups whose config dicts make up a job's specification, in this order
SPEC_GROUPS = ("shape", "skeleton", "rig", "pose", "motion", "method", "skeleton_deformer", "dss", "reference")


# ---------------------------------------------------------------------------- code fingerprint
def _files_digest(files) -> str:
    h = hashlib.sha256()
    for f in sorted(set(files)):
        p = Path(f)
        h.update(p.name.encode())
        h.update(p.read_bytes())
    return h.hexdigest()


@lru_cache(maxsize=1)
def package_fingerprint() -> str:
    """sha256 of skelbench's own sources and data (``skelbench/**/*.py``, the built-in figures,
    the method plugins of ``skelbench.methods``) — all but ``skelbench/reporting/``, which reads
    rows and cannot change one: any edit to them changes every job key."""
    pkg = Path(__file__).resolve().parents[1]
    roots = [pkg]
    spec = importlib.util.find_spec("skelbench.methods")
    roots += [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []
    files = [p for r in roots for pat in ("*.py", "*.yaml") for p in r.rglob(pat)
             if "__pycache__" not in p.parts and not p.is_relative_to(pkg / "reporting")]
    return _files_digest(files)


def code_fingerprint(*objects) -> str:
    """16 hex digits over :func:`package_fingerprint` and the source file of every object's class
    (or function) that lives outside the package: a user's own plugin module included."""
    inside = [Path(__file__).resolve().parents[1]]
    spec = importlib.util.find_spec("skelbench.methods")
    inside += [Path(p).resolve() for p in (spec.submodule_search_locations or [])] if spec else []
    extra = []
    for o in objects:
        if o is None:
            continue
        src = inspect.getsourcefile(o if inspect.isclass(o) or inspect.isfunction(o) else type(o))
        if src and not any(Path(src).resolve().is_relative_to(r) for r in inside):
            extra.append(src)
    h = hashlib.sha256(package_fingerprint().encode())
    if extra:
        h.update(_files_digest(extra).encode())
    return h.hexdigest()[:16]


def _object_spec(obj) -> dict:
    """A JSON-able description of an object passed instead of a config (its content, for the key)."""
    if isinstance(obj, Mesh):
        return {"mesh": obj.content_hash}
    if isinstance(obj, Rig):
        h = hashlib.sha256(obj.joints.tobytes() + obj.bones.tobytes() + obj.parents.tobytes() + "|".join(obj.names).encode())
        return {"rig": h.hexdigest()}
    if isinstance(obj, Pose):
        return {"pose": hashlib.sha256(obj.rotations.tobytes() + obj.translation.tobytes()).hexdigest()}
    cls = type(obj)
    params = {k: v for k, v in vars(obj).items() if not k.startswith("_")}
    return {"object": f"{cls.__module__}.{cls.__qualname__}", "params": json.loads(json.dumps(params, default=str))}


# ---------------------------------------------------------------------------- the root defaults
@lru_cache(maxsize=1)
def root_defaults() -> dict:
    """The group choices and the ``timing`` node of ``conf/config.yaml`` (the command line's defaults)."""
    from omegaconf import OmegaConf

    root = OmegaConf.load(config.CONF_DIR / "config.yaml")
    choices = {}
    for d in root.get("defaults", []):
        if isinstance(d, str) or d is None:
            continue
        for k, v in d.items():
            k = str(k).replace("optional ", "").strip()
            if k in config.GROUPS:
                choices[k] = None if v in (None, "null") else str(v)
    timing = OmegaConf.to_container(root.get("timing", {}), resolve=True)
    return {"choices": choices, "timing": timing}


# ---------------------------------------------------------------------------- results
@dataclass
class Prepared:
    """A built setup and what it cost (shared by the jobs that have the same inputs).

    ``setup`` the method's :class:`~skelbench.method.Setup` (on the DSS control mesh under
    ``dss``); ``dss`` the encoding or None; ``rest_pairs`` the rest mesh's intersecting face
    pairs; ``stats`` row columns of the preparation (times, counts, DSS errors);
    ``deformer`` the timed precompute of the skeleton deformer.
    """

    setup: Setup
    dss: object
    rest_pairs: np.ndarray
    stats: dict
    deformer: object = None
    fine_rest_pairs: np.ndarray | None = None


@dataclass
class Result:
    """What a job returns.

    Attributes
    ----------
    row : dict — the full row (every column the command line writes).
    mesh : the rest mesh the method ran on (the DSS control mesh under ``dss``).
    V : (n, 3) the deformed mesh; Sd : (n, 3) the deformed and S0 : (n, 3) the rest skeletal mesh;
    f : (n,) the union-of-balls function at V (eq. 6); info : what the method reported.
    fine, fine_faces : the decoded detailed DSS surface (None without ``dss``).
    frames : a motion sequence's per-frame table (pandas DataFrame, one line per frame; None for a
        single pose); frame_V (T, n, 3) float32 and frame_absf (T, n) float32 its meshes and |f|
        (V, Sd and f are then those of the last frame).
    """

    row: dict
    mesh: Mesh
    V: np.ndarray
    Sd: np.ndarray
    S0: np.ndarray
    f: np.ndarray
    info: dict = field(default_factory=dict)
    fine: np.ndarray | None = None
    fine_faces: np.ndarray | None = None
    frames: object = None
    frame_V: np.ndarray | None = None
    frame_absf: np.ndarray | None = None

    @property
    def key(self) -> str:
        return self.row["key"]


_PREPARED: dict = {}  # one prepared setup, keyed by its inputs (the last job's)
_REFERENCES: dict = {}  # the last elastic reference, keyed by setup, pose and options


# ---------------------------------------------------------------------------- the job
class Job:
    """A resolved job: names, configs and objects per group, its key; cheap to build (no mesh is
    loaded until :meth:`prepare`)."""

    def __init__(self, names: dict, configs: dict, objects: dict, *, cache_dir=None, repeats: int = 5,
                 min_block_s: float = 0.01):
        self.names, self.configs, self.objects = names, configs, objects
        self.cache_dir = cache_dir
        check_timing(repeats, min_block_s)
        self.repeats, self.min_block_s = int(repeats), float(min_block_s)
        self.spec = {g: (configs[g] if configs.get(g) is not None else _object_spec(objects[g]))
                     for g in SPEC_GROUPS if configs.get(g) is not None or objects.get(g) is not None}
        # config targets live in skelbench.* (config.ALLOWED_TARGETS): the package fingerprint covers them
        self.code = code_fingerprint(*objects.values())
        self.key = records.job_key({**self.spec, "code": self.code})

    @classmethod
    def resolve(cls, *, shape=None, skeleton=None, rig=None, figure=None, weights=None, pose=None, motion=None,
                method=None, skeleton_deformer=None, dss=None, reference=None, cache_dir=None,
                repeats: int | None = None, min_block_s: float | None = None) -> "Job":
        """Resolve every argument (see the module docstring); unknown names are one-line errors.

        ``motion`` (a ``conf/motion/`` name, a dict or a :class:`~skelbench.rigging.motion.Sequence`)
        replaces the pose: the job deforms every frame (:meth:`run`).  ``reference="elastic"`` adds
        every row's error against the quasi-static elastic solid (:mod:`skelbench.evaluation.elastic`)."""
        given = {"shape": shape, "skeleton": skeleton, "rig": rig, "pose": pose, "motion": motion, "method": method,
                 "skeleton_deformer": skeleton_deformer, "dss": dss, "reference": reference}
        defaults = root_defaults()
        names, configs, objects = {}, {}, {}
        for g, v in given.items():
            if v is None:
                v = defaults["choices"].get(g)
            names[g], configs[g], objects[g] = config.resolve(g, v)
        if figure is not None or weights is not None:
            rig_cfg = dict(configs.get("rig") or {})
            if isinstance(figure, Rig):
                objects["figure"] = figure
                rig_cfg.pop("figure", None)
            elif figure is not None:
                rig_cfg["figure"] = dict(figure)
            if weights is not None:
                rig_cfg["weights"] = dict(weights)
            configs["rig"] = rig_cfg
            if figure is not None:  # another figure than the rig config's: the row must not name that config
                names["rig"] = getattr(figure, "name", None) or "custom"
        if configs.get("motion") is not None or objects.get("motion") is not None:
            configs["pose"], objects["pose"], names["pose"] = None, None, ""  # a motion replaces the pose
        for g, off in (("dss", "off"), ("reference", "none")):  # a disabled entry is no part of the job
            c = configs.get(g)
            if c is not None and not c.get("enabled", False):
                configs[g], names[g] = None, off
        if configs.get("reference") is not None and (configs.get("motion") is not None or objects.get("motion") is not None):
            raise ConfigError("reference=elastic is for single poses (a motion would need one elastic solve per frame); "
                              "drop the motion or use reference=none")
        timing = defaults["timing"]
        return cls(names, configs, objects, cache_dir=cache_dir,
                   repeats=timing.get("repeats", 5) if repeats is None else repeats,
                   min_block_s=timing.get("min_block_s", 0.01) if min_block_s is None else min_block_s)

    # ------------------------------------------------------------------ building
    def _build(self, group: str, expect: type):
        obj = self.objects.get(group)
        if obj is None:
            obj = config.instantiate(self.configs[group], group)
        if not isinstance(obj, expect):
            raise ConfigError(f"{group} {self.names[group]!r} built a {type(obj).__name__}, not a {expect.__name__}")
        return obj

    def build_shape(self) -> Mesh:
        """The shape's mesh (validated by its target)."""
        return self._build("shape", Mesh)

    def build_method(self) -> Method:
        """The method, named by its config name."""
        m = self._build("method", Method)
        if self.configs.get("method") is not None:
            m.name = self.names["method"]
        return m

    def build_pose(self, rig: Rig) -> Pose:
        if self.objects.get("pose") is not None:
            return self.objects["pose"]
        return Pose.from_spec(rig, self.configs["pose"])

    def _setup_key(self) -> str:
        part = {g: self.spec.get(g) for g in ("shape", "skeleton", "rig", "skeleton_deformer", "dss")}
        fig = self.objects.get("figure")
        return records.job_key({**part, "figure": _object_spec(fig) if fig is not None else None, "code": self.code,
                                "cache": str(self.cache_dir)})

    def prepare(self) -> Prepared:
        """Build (or take from the last job with the same inputs) the :class:`Prepared` setup."""
        k = self._setup_key()
        if k in _PREPARED:
            return _PREPARED[k]
        stats = {}
        t0 = time.perf_counter()
        mesh = self.build_shape()
        stats["t_shape_s"] = time.perf_counter() - t0
        dss, fine_rest = None, None
        if self.configs.get("dss") is not None:  # deform the control mesh; the detail comes back as displacements
            from skelbench.geometry.dss import encode, encoding_error

            d = self.configs["dss"]
            t0 = time.perf_counter()
            dss = encode(mesh, target_faces=d["target_faces"], levels=d["levels"], max_hit=d["max_hit"])
            stats.update({"dss_control_faces": dss.control.n_faces, "dss_fine_faces": len(dss.faces),
                          "t_dss_encode_s": time.perf_counter() - t0,
                          **{f"dss_{k}": v for k, v in encoding_error(dss, mesh).items()}})
            fine_rest = self_intersection_pairs(dss.decode(), dss.faces)
            mesh = dss.control
        skel_params = dict(self.configs.get("skeleton") or {})
        skel = extract_skeleton(mesh, cache=self.cache_dir if self.cache_dir else True, **skel_params)
        stats.update({"t_skeleton_s": skel.info.get("t_total_s"), "skeleton_from_cache": bool(skel.info.get("from_cache")),
                      "t_skeleton_cache_read_s": skel.info.get("t_cache_read_s"), "poles_invalid": skel.info.get("n_invalid", 0)})
        rig_cfg = self.configs.get("rig") or {}
        rig = self.objects.get("figure") or self.objects.get("rig")
        if rig is None:
            if "figure" not in rig_cfg:
                raise ConfigError("rig needs a figure (kind: two_bone | file | registry | builtin)")
            rig = build_figure(mesh.V, **rig_cfg["figure"])
        t0 = time.perf_counter()
        W_mesh, W_skel = setup_weights(mesh.V, mesh.F, skel.centers, rig, **(rig_cfg.get("weights") or {"kind": "logistic"}))
        stats["t_weights_s"] = time.perf_counter() - t0
        check_rig(mesh, rig, W_mesh)
        deformer = self._build("skeleton_deformer", SkeletonDeformer)
        if self.configs.get("skeleton_deformer") is not None:
            deformer.name = self.names["skeleton_deformer"]
        bare = Setup(mesh, skel, rig, W_mesh, W_skel, deformer)
        timed = measure(lambda: deformer.precompute(bare), self.repeats, self.min_block_s)
        setup = Setup(mesh, skel, rig, W_mesh, W_skel, deformer, timed.value)
        prep = Prepared(setup, dss, self_intersection_pairs(mesh.V, mesh.F), stats, timed, fine_rest)
        _PREPARED.clear()
        _PREPARED[k] = prep
        return prep

    def reference(self, setup: Setup, pose: Pose):
        """The elastic reference of this job's shape, figure and pose (solved once, then read from the
        disk cache; kept in memory for the other methods of a sweep) and the seconds this call spent
        on it (0 when the process already had it)."""
        from skelbench.evaluation.elastic import solve_reference

        opts = {k: v for k, v in self.configs["reference"].items() if k != "enabled"}
        k = records.job_key({"setup": self._setup_key(), "pose": _object_spec(pose), "reference": opts})
        if k in _REFERENCES:
            return _REFERENCES[k], 0.0
        t0 = time.perf_counter()
        ref = solve_reference(setup, pose, cache=Path(self.cache_dir) if self.cache_dir else True, **opts)
        _REFERENCES.clear()
        _REFERENCES[k] = ref
        return ref, time.perf_counter() - t0

    def reference_scores(self, setup: Setup, pose: Pose, V: np.ndarray) -> dict:
        """The ``ref_*`` columns of a row: ``V``'s errors against the elastic reference."""
        from skelbench.evaluation.elastic import reference_errors

        ref, t = self.reference(setup, pose)
        return {**reference_errors(V, ref, setup, pose), "reference_from_cache": bool(ref.info.get("from_cache", False)),
                "t_reference_s": t, "reference_newton_iterations": int(sum(ref.info.get("newton_iterations", []) or [0]))}

    # ------------------------------------------------------------------ running
    def base_row(self) -> dict:
        """The columns a row has whatever happens (also those of a failed row)."""
        names = {k: v for k, v in self.names.items() if k not in ("dss", "reference")}
        return {**names, "dss": self.configs.get("dss") is not None, "reference": self.names.get("reference", "none"), "key": self.key, "code": self.code,
                "params": json.dumps(self.spec.get("method"), sort_keys=True, default=str),
                "spec": json.dumps(self.spec, sort_keys=True, default=str), **records.provenance()}

    @property
    def is_sequence(self) -> bool:
        return self.configs.get("motion") is not None or self.objects.get("motion") is not None

    def build_motion(self, rig: Rig):
        """The motion sequence for ``rig`` (checked against the rig it is written for)."""
        from skelbench.rigging.motion import check_motion_rig, load_motion

        seq = self.objects.get("motion")
        if seq is None:
            check_motion_rig(self.configs["motion"], self.names.get("rig", ""), self.names["motion"])
            seq = load_motion(rig, self.configs["motion"], name=self.names["motion"])
        return seq.check(rig)

    def run(self) -> Result:
        """Run the job (see the module docstring); raises :class:`SkelbenchError` on bad input."""
        if self.is_sequence:
            return self.run_sequence()
        from skelbench import threads
        from skelbench.evaluation.metrics import score

        prep = self.prepare()
        setup = prep.setup
        mesh = setup.mesh
        method = self.build_method()
        pose = self.build_pose(setup.rig)
        reps, blk = self.repeats, self.min_block_s
        pre = measure(lambda: method.precompute(setup), reps, blk)
        state = pre.value
        sk, dfm = time_pose(setup, method, state, pose, reps, blk)
        V, info = dfm.value
        V = _check_output(method.name, V, mesh.V.shape)
        met = measure(lambda: score(V, setup, pose, rest_pairs=prep.rest_pairs, return_f=True), reps, blk)
        scores, f = met.value
        if self.configs.get("reference") is not None:
            scores = {**scores, **self.reference_scores(setup, pose, V)}
        Sd = setup.deformed_skeleton(pose)
        row = {**self.base_row(), **prep.stats, **scores, **setup.deformed_skeleton_info(pose),
               "status": "ok", "error": "", "vertices": mesh.n_vertices, "triangles": mesh.n_faces,
               "bbox_diagonal": mesh.bbox_diagonal,
               "timing_repeats": reps,
               "t_skeleton_precompute_s": prep.deformer.median_s, "t_first_skeleton_precompute_s": prep.deformer.first_s,
               "t_skeleton_deform_s": sk.median_s, "t_first_skeleton_deform_s": sk.first_s,
               "t_precompute_s": pre.median_s, "t_first_precompute_s": pre.first_s,
               "t_deform_s": dfm.median_s, "t_first_deform_s": dfm.first_s,
               "t_metrics_s": met.median_s, "t_first_metrics_s": met.first_s,
               "threads": json.dumps(threads.report(), sort_keys=True)}
        hist = info.get("evolution")
        if hist:
            row["evolution_iterations"] = len(hist) - 1
            row["eps_before_evolution"] = hist[0]["eps"]
            steps = [h["t_iter_s"] for h in hist[1:]]
            row["t_evolution_iter_s"] = float(np.median(steps)) if steps else 0.0
        out = Result(records.ordered(row), mesh, V, Sd, setup.skel.centers, f, info)
        if prep.dss is not None:
            t0 = time.perf_counter()
            out.fine, out.fine_faces = prep.dss.decode(V), prep.dss.faces
            out.row["t_dss_decode_s"] = time.perf_counter() - t0
            rep = self_intersection_report(out.fine, prep.dss.faces, prep.fine_rest_pairs)
            out.row.update({f"dss_fine_{k}": v for k, v in rep.items()})
        return out


    def run_sequence(self) -> Result:
        """Run a motion job: precompute once, then every frame in order — the skeleton deformer, the
        method (:meth:`~skelbench.method.Method.deform_next`, given the previous frame) and the
        metrics, each frame timed once (the first frame is deformed once more beforehand, untimed
        for the medians: its time, compilation included, is ``t_first_frame_s``).  The frames are
        timed in a first pass that deforms them back to back, as a player runs them
        (:func:`time_frames`), and scored in a second that deforms them again: neither the metrics'
        memory traffic nor the keeping of every result lands in a frame's time.  The row holds the
        per-sequence metrics, :attr:`Result.frames` the per-frame values.

        Per sequence: ``eps`` and ``eps_mean`` the mean over frames of ε, ``eps_max`` its maximum,
        ``frames_with_new_self_intersections``, ``frame_time_median_s`` / ``frame_time_p95_s`` (a
        frame = S^d and the method's deform), ``jitter`` = the mean over vertices and inner frames
        of ``|x_i(k+1) − 2 x_i(k) + x_i(k−1)|`` over the bbox diagonal, ``jitter_skeleton`` the
        same of S^d (the motion's own acceleration: a method's jitter beyond it is its own),
        ``volume_change_max`` the largest |relative volume change| over the frames.
        """
        from skelbench import threads
        from skelbench.evaluation.metrics import score

        prep = self.prepare()
        setup = prep.setup
        mesh = setup.mesh
        seq = self.build_motion(setup.rig)
        poses = seq.poses()
        method = self.build_method()
        pre = measure(lambda: method.precompute(setup), self.repeats, self.min_block_s)
        state = pre.value
        t0 = time.perf_counter()
        setup.deform_skeleton(poses[0])
        method.deform_next(state, poses[0], None)
        t_first = time.perf_counter() - t0
        diag = mesh.bbox_diagonal
        T, n = len(poses), mesh.n_vertices
        frame_V = np.empty((T, n, 3), np.float32)
        frame_absf = np.empty((T, n), np.float32)
        frames, last3, last3_s = [], [], []
        acc = {"x": 0.0, "s": 0.0, "k": 0}
        # Two passes: time_frames, then the frames again, each scored (see time_frames for why)
        timed = time_frames(prep, method, state, poses)
        for k, pose, Sd, V, info, _ in deform_frames(prep, method, state, poses, decode=False):
            t2b = time.perf_counter()
            sc, f = score(V, setup, pose, rest_pairs=prep.rest_pairs, return_f=True)
            t3 = time.perf_counter()
            hist = info.get("evolution")
            t_sk, t_def, t_dec = timed[k]
            frames.append({"frame": k, "time_s": float(seq.times[k]), "eps": sc["eps"], "eps_max_abs_f": sc["eps_max"],
                           "self_intersections": sc["self_intersections"],
                           "self_intersections_new": sc["self_intersections_new"], "volume_change": sc["volume_change"],
                           "thickness_mean": sc["thickness_mean"], "detail_error": sc["detail_error"],
                           "evolution_iterations": (len(hist) - 1) if hist else None,
                           "t_skeleton_deform_s": t_sk, "t_deform_s": t_def, "t_dss_decode_s": t_dec,
                           "t_frame_s": t_sk + t_def + t_dec, "t_metrics_s": t3 - t2b})
            frame_V[k], frame_absf[k] = V, np.abs(f)
            last3, last3_s = (last3 + [V])[-3:], (last3_s + [Sd])[-3:]
            if len(last3) == 3:
                acc["x"] += float(np.linalg.norm(last3[2] - 2 * last3[1] + last3[0], axis=1).mean())
                acc["s"] += float(np.linalg.norm(last3_s[2] - 2 * last3_s[1] + last3_s[0], axis=1).mean())
                acc["k"] += 1
        import pandas as pd

        fr = pd.DataFrame(frames)
        ft = fr["t_frame_s"].to_numpy()
        row = {**self.base_row(), **prep.stats, "status": "ok", "error": "", "vertices": mesh.n_vertices,
               "triangles": mesh.n_faces, "bbox_diagonal": diag, "frames": T, "fps": seq.fps,
               "eps": float(fr["eps"].mean()), "eps_mean": float(fr["eps"].mean()), "eps_max": float(fr["eps"].max()),
               "eps_rel": float(fr["eps"].mean() / diag),
               "self_intersections": int(fr["self_intersections"].max()),
               "self_intersections_new": int(fr["self_intersections_new"].max()),
               "self_intersections_rest": int(len(prep.rest_pairs)),
               "frames_with_new_self_intersections": int((fr["self_intersections_new"] > 0).sum()),
               "thickness_mean": float(fr["thickness_mean"].mean()), "detail_error": float(fr["detail_error"].mean()),
               "volume_change": float(fr["volume_change"].iloc[int(np.argmax(np.abs(fr["volume_change"])))]),
               "volume_change_max": float(np.abs(fr["volume_change"]).max()),
               "jitter": acc["x"] / acc["k"] / diag if acc["k"] else 0.0,
               "jitter_skeleton": acc["s"] / acc["k"] / diag if acc["k"] else 0.0,
               "frame_time_median_s": float(np.median(ft)), "frame_time_p95_s": float(np.percentile(ft, 95)),
               "t_first_frame_s": t_first, "timing_repeats": self.repeats,
               "t_skeleton_precompute_s": prep.deformer.median_s, "t_first_skeleton_precompute_s": prep.deformer.first_s,
               "t_skeleton_deform_s": float(fr["t_skeleton_deform_s"].median()),
               "t_precompute_s": pre.median_s, "t_first_precompute_s": pre.first_s,
               "t_deform_s": float(fr["t_deform_s"].median()), "t_metrics_s": float(fr["t_metrics_s"].median()),
               "threads": json.dumps(threads.report(), sort_keys=True)}
        if fr["evolution_iterations"].notna().any():
            row["evolution_iterations"] = float(fr["evolution_iterations"].mean())
        out = Result(records.ordered(row), mesh, V, setup.deformed_skeleton(poses[-1]), setup.skel.centers, f, info)
        out.info = {k: v for k, v in info.items() if k != "evolution"}  # a sequence keeps no per-frame history here
        out.frames, out.frame_V, out.frame_absf = fr, frame_V, frame_absf
        return out


def time_pose(setup, method: Method, state, pose, repeats: int, min_block_s: float):
    """The timed stages of a single pose, as :meth:`Job.run` reports them: ``(skeleton deform,
    method deform)`` :class:`~skelbench.harness.timing.Measurement` s, in that order (the method
    reads the S^d the first leaves in the setup); ``state`` is ``method.precompute(setup)``."""
    sk = measure(lambda: setup.deform_skeleton(pose), repeats, min_block_s)
    return sk, measure(lambda: method.deform_verbose(state, pose), repeats, min_block_s)


def deform_frames(prep: Prepared, method: Method, state, poses, *, decode: bool = True):
    """The frames of a motion job, deformed back to back as a player runs them: yields ``(k,
    pose, S^d, V, info, (t_skeleton_deform_s, t_deform_s, t_dss_decode_s))`` per frame, V from
    ``method.deform_next`` given the previous frame (checked), and with ``decode`` DSS's decode
    (part of a DSS frame's cost; the time 0 without it).  Keeps nothing but the previous frame."""
    setup, mesh = prep.setup, prep.setup.mesh
    prev = None
    for k, pose in enumerate(poses):  # frames (tens to hundreds), each vectorised over vertices
        t0 = time.perf_counter()
        Sd = setup.deformed_skeleton(pose)
        t1 = time.perf_counter()
        V, info = method.deform_next(state, pose, prev)
        t2 = time.perf_counter()
        V = _check_output(f"{method.name} (frame {k})", V, mesh.V.shape)
        t_dec = 0.0
        if decode and prep.dss is not None:
            t_d = time.perf_counter()
            prep.dss.decode(V)
            t_dec = time.perf_counter() - t_d
        prev = (pose, V, info)
        yield k, pose, Sd, V, info, (t1 - t0, t2 - t1, t_dec)


def time_frames(prep: Prepared, method: Method, state, poses) -> list[tuple[float, float, float]]:
    """The timed pass of a motion job: :func:`deform_frames` with the collector off (as
    :func:`~skelbench.harness.timing.measure`), keeping only the times.  Returns
    ``(t_skeleton_deform_s, t_deform_s, t_dss_decode_s)`` per frame.

    Apart from the metrics, because a frame timed right after the previous frame's metrics (which
    stream far more memory than a frame) found its data evicted from the caches, and a frame whose
    result was kept paid the page faults of fresh memory: at 19.6K, 1.5-3.7x a single pose (timed
    back to back, recycling its arrays); timed apart, 0.9-1.1x.  :meth:`Job.run_sequence` then
    deforms the frames again to score them (the methods are deterministic: a contract test).
    """
    enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        return [t for *_, t in deform_frames(prep, method, state, poses)]
    finally:
        if enabled:
            gc.enable()


def _check_output(name: str, V, shape) -> np.ndarray:
    """A method's output as (n, 3) float64, refused with the method's name unless finite."""
    V = np.asarray(V)
    if V.shape != shape:
        raise SkelbenchError(f"method {name} returned an array of shape {V.shape}, expected {shape}")
    if not np.issubdtype(V.dtype, np.floating):
        raise SkelbenchError(f"method {name} returned dtype {V.dtype}, expected float64")
    V = np.asarray(V, dtype=np.float64)
    if not np.isfinite(V).all():
        bad = int((~np.isfinite(V).all(axis=1)).sum())
        raise SkelbenchError(f"method {name} returned NaN/Inf at {bad} of {len(V)} vertices")
    return V


def run(**kwargs) -> Result:
    """Run one job from Python: ``skelbench.run(shape=..., method=..., pose=...)`` (see the module
    docstring and :meth:`Job.resolve` for the arguments); returns a :class:`Result`."""
    return Job.resolve(**kwargs).run()


def build_setup(**kwargs) -> Setup:
    """The :class:`~skelbench.method.Setup` a job with these arguments would give its method
    (``shape``, ``skeleton``, ``rig``, ``figure``, ``weights``, ``skeleton_deformer``, ``dss``,
    ``cache_dir``): what tests and studies that call a method's stages directly start from."""
    return Job.resolve(**kwargs).prepare().setup


def load_results(results_dir) -> "pandas.DataFrame":  # noqa: F821
    """Every row in ``<results_dir>/rows`` as one pandas DataFrame (one line per job)."""
    return records.collect(results_dir)
