"""Frame rates of motion sequences (issue 15): frames per second per method, deformation alone and
with the metrics, and a frame's cost against a single pose's of the same setup in the same run.

A frame is the skeleton deformer and the method's deform (the sequence job's ``t_frame_s``). Its
baseline is the same pose run as a single pose, timed as the single-pose job times it (steady
state: :func:`skelbench.harness.timing.measure` of ``deform_skeleton`` and of the method's
deform), for a sample of the sequence's own frames, in rounds alternating with the sequence's
timed pass (:func:`skelbench.harness.job.time_frames`, the job's own).  The ratio is the median
over those frames of frame / single pose: a frame is timed once and a single pose is a median, and
the median of the ratios is not swayed by the one frame a context switch hits.  "A frame of a
sequence costs what a single pose costs": nothing recomputed per frame that a pose does not need.
Frame by frame and not one middle pose, because an iterative method's work differs from pose to
pose (the flow stops after 2 to 50 iterations).
"""
from __future__ import annotations


def _motion(name: str, fps: float | None) -> dict:
    from skelbench.harness.config import load_entry

    spec = load_entry("motion", name)
    if fps is not None:  # the same keys at a lower frame rate (each key on a frame): fewer frames at 346K
        last = max(float(k.get("time", 0.0)) for k in spec["keys"])
        spec = {**spec, "fps": fps, "frames": int(round(last * fps)) + 1}
    return {**spec, "_name_": name}


#: frames of each sequence timed again as single poses (evenly spaced, the first and last included)
SAMPLE_FRAMES = 9


def single_pose_s(job, method, state, pose, repeats: int = 5) -> float:
    """Steady-state seconds of ``pose`` as :meth:`skelbench.harness.job.Job.run` times a single pose
    (:func:`skelbench.harness.job.time_pose`: the skeleton deformer's and the method's deform
    medians), plus DSS's decode; ``state`` is ``method.precompute`` of the job's setup."""
    from skelbench.harness.job import time_pose
    from skelbench.harness.timing import measure

    prep = job.prepare()
    sk, dfm = time_pose(prep.setup, method, state, pose, repeats, job.min_block_s)
    dec = 0.0
    if prep.dss is not None:
        V = dfm.value[0]
        dec = measure(lambda: prep.dss.decode(V), repeats, job.min_block_s).median_s
    return sk.median_s + dfm.median_s + dec


#: rounds of (the timed pass of every frame, then the sampled frames as single poses), alternating so
#: that a slow spell of a shared machine hits both sides (as benchmarks.__main__.measure_pair)
ROUNDS = 3


def frame_rates(label: str, shape: str, rig: str, motion: str, methods, *, fps: float | None = None,
                dss: str | None = None) -> list[dict]:
    """One record per method: ``median_s`` a frame (the median over the sequence job's frames),
    ``ratio`` the median over the sampled frames of (that frame's time in the sequence's timed pass,
    :func:`skelbench.harness.job.time_frames`) over (the same pose as a single pose), each the
    median of ``ROUNDS`` alternating rounds; ``baseline_s`` the single poses' median; the rates."""
    import numpy as np

    import skelbench
    from skelbench.harness.job import Job, time_frames

    spec = _motion(motion, fps)
    out = []
    for m in methods:
        seq = skelbench.run(shape=shape, rig=rig, motion=spec, method=m, dss=dss, repeats=1)
        T = int(seq.row["frames"])
        ks = np.unique(np.linspace(0, T - 1, min(T, SAMPLE_FRAMES)).round().astype(int))
        job = Job.resolve(shape=shape, rig=rig, motion=spec, method=m, dss=dss)
        prep = job.prepare()
        poses = job.build_motion(prep.setup.rig).poses()
        method = job.build_method()
        state = method.precompute(prep.setup)
        framed, single = [], []
        for _ in range(ROUNDS):
            framed.append([sum(time_frames(prep, method, state, poses)[k]) for k in ks])
            single.append([single_pose_s(job, method, state, poses[k]) for k in ks])
        framed, single = np.median(framed, axis=0), np.median(single, axis=0)
        frame = seq.row["frame_time_median_s"]
        metrics = seq.row["t_metrics_s"]
        out.append({"stage": f"frame/{m}", "mesh": label, "triangles": int(seq.row["triangles"]), "median_s": frame,
                    "peak_mb": 0.0, "baseline": f"the same poses as single poses ({len(ks)} of the frames; "
                                                "skeleton deform + deform, steady state)",
                    "baseline_s": float(np.median(single)), "ratio": float(np.median(framed / single)),
                    "frames": T, "frames_sampled": len(ks), "rounds": ROUNDS,
                    "fps_deform": 1.0 / frame, "fps_with_metrics": 1.0 / (frame + metrics),
                    "frame_time_p95_s": seq.row["frame_time_p95_s"], "motion": motion, "dss": dss == "on"})
    return out


def records(quick: bool) -> list[dict]:
    """The frame-rate records: the paper's method and SSD at 19.6K, and at 346K dense and through DSS
    (quick: the 4.9K ellipsoid)."""
    if quick:
        return frame_rates("ellipsoid 4.9K", "ellipsoid_fig12", "auto", "ellipsoid_bend", ("variational", "ssd"), fps=8)
    out = frame_rates("ellipsoid 19.6K", "ellipsoid_fig13", "auto", "ellipsoid_bend",
                      ("variational", "variational_evolved", "ssd", "dqs"))
    out += frame_rates("armadillo 346K", "armadillo_346k", "armadillo", "armadillo_gymnastics", ("variational", "ssd"),
                       fps=5)
    out += frame_rates("armadillo 346K (DSS 5.2K + 332K)", "armadillo_346k", "armadillo", "armadillo_gymnastics",
                       ("variational", "variational_evolved"), fps=5, dss="on")
    return out
