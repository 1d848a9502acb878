"""The motion study's report: every method on every motion, from the rows and frames alone.

    skelbench-animation RESULTS_DIR [--out reports/motion]

reads the motion rows of ``RESULTS_DIR`` (``experiments/motion/run.py`` makes them), their
per-frame tables and every frame's mesh (``meshes/<key>_frames.npz``), and writes, per case
(shape × motion): a video with every method side by side coloured by |f|
(:func:`skelbench.reporting.video.render_sequences`), plots of ε and of jitter over time, and a
``report.md`` with the table of every per-sequence metric and what the flow (9) does between
frames.  Every number is read from the rows and frames; none is typed here.

Jitter over time, frame k: the mean over the vertices of ``|x_i(k+1) − 2 x_i(k) + x_i(k−1)|``
over the bbox diagonal (the row's ``jitter`` is its mean over the inner frames); the same of
the deformed skeletal mesh is the motion's own, so a method's excess over it is its own.
"Popping" of a frame: its ε above the mean of its two neighbours' (a spike a viewer sees), and
a new self-intersection that appears or disappears from one frame to the next.
"""
from __future__ import annotations

import argparse
import json
import os
from pathlib import Path

import numpy as np

from skelbench.atomic import write_text_atomic
from skelbench.harness import records
from skelbench.reporting.report import md_table, method_order

#: (azimuth, elevation) per shape for the videos (y up in every registry mesh)
VIEWS = {"ellipsoid_fig13": (25.0, 35.0), "elephant": (60.0, 10.0), "homer": (0.0, 10.0), "armadillo": (180.0, 10.0)}
#: the per-sequence columns of the table, as (row column, header)
TABLE = [("eps_mean", "ε mean"), ("eps_max", "ε max"), ("frames_with_new_self_intersections", "frames with new self-int."),
         ("self_intersections_new", "new self-int. (max)"), ("jitter", "jitter"), ("jitter_skeleton", "jitter of S^d"),
         ("volume_change_max", "max |volume change|"), ("thickness_mean", "thickness"), ("evolution_iterations", "flow iterations / frame"),
         ("frame_time_median_s", "frame s (median)"), ("frame_time_p95_s", "frame s (p95)")]


def label(r) -> str:
    """A row's method, with ``warm start`` when its flow starts from the previous frame."""
    spec = json.loads(r["spec"]) if isinstance(r.get("spec"), str) else {}
    warm = (spec.get("method") or {}).get("warm_start")
    return f"{r['method']} (warm start)" if warm else str(r["method"])


def jitter_over_time(V: np.ndarray, diag: float) -> np.ndarray:
    """(T−2,) the mean |second time difference| of the frames ``V`` (T, n, 3), over ``diag``."""
    V = np.asarray(V, dtype=np.float64)
    if len(V) < 3:
        return np.zeros(0)
    return np.linalg.norm(V[2:] - 2 * V[1:-1] + V[:-2], axis=2).mean(axis=1) / diag


def popping(frames) -> dict:
    """What a viewer sees as pops, from one job's per-frame table: ``eps_spike_max`` (the largest ε
    of a frame above the mean of its neighbours'), ``self_intersection_flips`` (frames where new
    self-intersections appear or vanish)."""
    e = frames["eps"].to_numpy()
    spike = float(np.max(e[1:-1] - 0.5 * (e[:-2] + e[2:]))) if len(e) >= 3 else 0.0
    si = frames["self_intersections_new"].to_numpy() > 0
    return {"eps_spike_max": spike, "self_intersection_flips": int(np.count_nonzero(si[1:] != si[:-1]))}


def _plots(case_rows, results_dir: Path, frames, path: Path, diag: float) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(12, 4))
    for _, r in case_rows.iterrows():
        f = frames[frames["key"] == r["key"]]
        axes[0].plot(f["time_s"], f["eps"], lw=1.2, label=label(r))
        z = results_dir / "meshes" / f"{r['key']}_frames.npz"
        if z.exists():
            with np.load(z) as a:
                j = jitter_over_time(a["V"], diag)
            axes[1].plot(f["time_s"].to_numpy()[1:-1], j, lw=1.2, label=label(r))
    axes[0].set_yscale("symlog", linthresh=1e-3)
    axes[0].set_ylabel("ε = Σ|f| per frame")
    axes[1].set_yscale("log")
    axes[1].set_ylabel("jitter per frame (|Δ²x| / diagonal)")
    for ax in axes:
        ax.set_xlabel("time (s)")
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize=7, ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def build_animation(results_dir: str | os.PathLike, out_dir: str | os.PathLike, *, videos: bool = True) -> Path:
    """Write the motion study's report (see the module docstring) into ``out_dir``; returns report.md."""
    from skelbench.reporting.video import render_sequences

    results_dir, out = Path(results_dir), Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    df = records.collect(results_dir)
    ok = df[(df["status"] == "ok") & (df["motion"].fillna("").astype(str) != "")].copy() if len(df) else df
    if ok.empty:
        raise FileNotFoundError(f"no finished motion rows in {results_dir}/rows: run experiments/motion/run.py first")
    frames = records.collect_frames(results_dir, list(ok["key"]))
    records.save_table(ok, out)
    write_text_atomic(out / "frames.csv", frames.drop(columns=["spec"]).to_csv(index=False))
    ok["label"] = [label(r) for _, r in ok.iterrows()]
    lines = ["# skelbench motion study: every method on animated sequences", "",
             f"{len(ok)} motion jobs from `{results_dir.name}/rows`; every number below is read from the rows and "
             "their per-frame tables (`results.csv`, `frames.csv`). A frame's time is the skeleton deformer's and the "
             "method's deform, timed in a pass that runs the frames back to back (the metrics in a second pass); "
             "jitter is the mean |second time difference| of the vertices over the "
             "bbox diagonal, beside the same of the deformed skeletal mesh (the motion's own).", ""]
    for (shape, motion), g in ok.groupby(["shape", "motion"], sort=True):
        order = {m: i for i, m in enumerate(method_order(g["method"]))}
        g = g.assign(_o=g["method"].map(order)).sort_values(["_o", "label"]).drop(columns="_o")
        t = g[["label", *[c for c, _ in TABLE if c in g.columns]]].rename(columns={"label": "method", **dict(TABLE)})
        t.insert(len(t.columns), "fps (deform)", 1.0 / g["frame_time_median_s"].astype(float).to_numpy())
        pops = [popping(frames[frames["key"] == k]) for k in g["key"]]
        t["ε spike max"] = [p["eps_spike_max"] for p in pops]
        t["self-int. flips"] = [p["self_intersection_flips"] for p in pops]
        diag = float(g["bbox_diagonal"].iloc[0])
        tag = f"{shape}_{motion}"
        _plots(g, results_dir, frames, out / f"{tag}.png", diag)
        lines += [f"## {shape} / {motion} ({int(g['frames'].iloc[0])} frames at {g['fps'].iloc[0]:g} fps, "
                  f"{int(g['vertices'].iloc[0])} vertices)", "", md_table(t), "", f"![ε and jitter over time]({tag}.png)", ""]
        best = {c: t.loc[t[h].astype(float).idxmin(), "method"] for c, h in (("eps_mean", "ε mean"), ("jitter", "jitter"))}
        lines += [f"Lowest mean ε: **{best['eps_mean']}**; least jitter: **{best['jitter']}**.", ""]
        if videos:
            panels = []
            for _, r in g.iterrows():
                z = results_dir / "meshes" / f"{r['key']}_frames.npz"
                if z.exists():
                    with np.load(z) as a:
                        panels.append({"title": r["label"], "F": a["F"], "V": a["V"], "absf": a["absf"]})
            if panels:
                video = render_sequences(panels, out / f"{tag}.mp4", fps=float(g["fps"].iloc[0]),
                                         view=VIEWS.get(shape, (0.0, 10.0)), panel_size=(260, 260), columns=6,
                                         title=f"{shape} / {motion}: colour = |f|")
                lines += [f"Video: [`{video.name}`]({video.name}) — every method side by side, coloured by |f|.", ""]
    flow = ok[ok["method"] == "variational_evolved"]
    if len(flow):
        lines += ["## Does the flow (9) pop between frames?", "",
                  "The evolution runs anew in every frame (cold) or from the previous frame's result moved as the "
                  "reconstruction moved (warm start). Its jitter beside the reconstruction's own (`variational`) and "
                  "the skeleton's, its ε spikes and how often new self-intersections appear or vanish:", ""]
        rows = []
        for (shape, motion), g in ok.groupby(["shape", "motion"], sort=True):
            base = g[g["method"] == "variational"]
            for _, r in g[g["method"] == "variational_evolved"].iterrows():
                p = popping(frames[frames["key"] == r["key"]])
                rows.append({"case": f"{shape}/{motion}", "flow": r["label"], "jitter": r["jitter"],
                             "jitter (variational)": float(base["jitter"].iloc[0]) if len(base) else None,
                             "jitter of S^d": r["jitter_skeleton"], "ε mean": r["eps_mean"], "ε spike max": p["eps_spike_max"],
                             "self-int. flips": p["self_intersection_flips"],
                             "flow iterations / frame": r.get("evolution_iterations")})
        import pandas as pd

        lines += [md_table(pd.DataFrame(rows)), ""]
    return write_text_atomic(out / "report.md", "\n".join(lines))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="skelbench-animation", description=__doc__.split("\n\n")[0])
    ap.add_argument("results_dir")
    ap.add_argument("--out", default="reports/motion")
    ap.add_argument("--no-videos", action="store_true", help="tables and plots only")
    a = ap.parse_args(argv)
    try:
        print(build_animation(a.results_dir, a.out, videos=not a.no_videos))
    except FileNotFoundError as e:
        raise SystemExit(f"skelbench-animation: error: {e}") from None


if __name__ == "__main__":
    main()
