"""Reports: merge a sweep's rows, write tables, plots and a markdown report.

    skelbench-report RESULTS_DIR [--out OUT_DIR] [--paper fig13]

writes ``results.parquet``, ``results.csv``, ``report.md`` and PNG figures into OUT_DIR (default
``RESULTS_DIR/report``).  Every number in the report is read from the rows (nothing typed by
hand, except the paper's published values, which are labelled as such).  With ``--paper fig13``
it adds the paper's Fig. 13 values beside ours, a Fig. 13-style panel figure coloured by |f|,
the ε-per-iteration plot of the evolution, and the deformed meshes as PLY with |f| per vertex.
"""
from __future__ import annotations

import argparse
import json
import logging
import os
import shutil
from pathlib import Path

import numpy as np

from . import records
from .atomic import write_text_atomic

log = logging.getLogger(__name__)

#: the paper's Fig. 13 (19.6K-triangle ellipsoid): time in seconds and ε = Σ f at the vertices
PAPER_FIG13 = {
    "ssd": {"paper_time_s": 2.3, "paper_eps": 20.2, "label": "(c) SSD"},
    "homotopy": {"paper_time_s": 2.7, "paper_eps": 19.6, "label": "(d) homotopy [YBS03], reconstructed"},
    "blending": {"paper_time_s": 14.8, "paper_eps": 11.8, "label": "(e) weighted blending [Blo02], reconstructed"},
    "variational": {"paper_time_s": 2.9, "paper_eps": 3.8, "label": "(f) variational (this paper)"},
    "variational_evolved": {"paper_time_s": None, "paper_eps": 0.2, "label": "(f) + evolution (9)"},
}
METHOD_ORDER = ["ssd", "dqs", "homotopy", "blending", "envelope", "variational", "variational_evolved"]


def _order(methods) -> list:
    known = [m for m in METHOD_ORDER if m in set(methods)]
    return known + sorted(set(methods) - set(known))


def _md_table(df, floatfmt: str = ".4g") -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(str(c) for c in cols) + " |", "|" + "---|" * len(cols)]
    for _, r in df.iterrows():
        cells = []
        for c in cols:
            v = r[c]
            if isinstance(v, (float, np.floating)):
                cells.append("–" if not np.isfinite(v) else format(float(v), floatfmt))
            elif v is None:
                cells.append("–")
            else:
                cells.append(str(v))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary_table(df):
    """One line per (shape, pose, method) of the ok rows: ε, times, self-intersections, detail."""
    import pandas as pd

    ok = df[df["status"] == "ok"].copy()
    if ok.empty:
        return pd.DataFrame()
    ok["t_total_s"] = ok["t_precompute_s"].astype(float) + ok["t_deform_s"].astype(float)
    if "skeleton_deformer" not in ok.columns:
        ok["skeleton_deformer"] = "ssd"
    ok["skeleton_deformer"] = ok["skeleton_deformer"].fillna("ssd")
    cols = ["shape", "pose", "method", "skeleton_deformer", "eps", "eps_rel", "eps_signed", "self_intersections",
            "self_intersections_new", "thickness_mean", "volume_change", "detail_error", "skel_area_distortion",
            "area_distortion", "t_skeleton_s", "t_precompute_s", "t_deform_s", "t_total_s", "evolution_iterations",
            "t_evolution_iter_s"]
    ok = ok[[c for c in cols if c in ok.columns]]
    ok["_o"] = ok["method"].map({m: i for i, m in enumerate(_order(ok["method"]))})
    return ok.sort_values(["shape", "pose", "_o", "skeleton_deformer"], ascending=[True, True, True, False]) \
        .drop(columns="_o").reset_index(drop=True)


def fig13_table(df):
    """Ours beside the paper's Fig. 13 values (ε, time) for the methods the paper shows."""
    import pandas as pd

    s = summary_table(df)
    rows = []
    for _, r in s.iterrows():
        p = PAPER_FIG13.get(r["method"], {})
        rows.append({"method": r["method"] + ("" if r["skeleton_deformer"] == "ssd" else f" ({r['skeleton_deformer']} skeleton)"),
                     "paper panel": p.get("label", "–"), "ε (ours)": r["eps"],
                     "ε (paper)": p.get("paper_eps"), "time s (ours: precompute + deform)": r["t_total_s"],
                     "time s (paper, 1.7 GHz P4)": p.get("paper_time_s"),
                     "self-intersections (new)": int(r["self_intersections_new"])})
    return pd.DataFrame(rows)


# ---------------------------------------------------------------------------- figures
def _bar_eps(s, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    labels = [f"{m}\n{sh}/{p}" if s[["shape", "pose"]].drop_duplicates().shape[0] > 1 else m
              for m, sh, p in zip(s["method"], s["shape"], s["pose"])]
    ax.bar(range(len(s)), s["eps"].astype(float), color="#4477aa")
    ax.set_yscale("log")
    ax.set_xticks(range(len(s)), labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("ε = Σ|f| (log)")
    ax.set_title("union-of-balls error per method")
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _bar_times(s, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 3.6))
    x = np.arange(len(s))
    bottom = np.zeros(len(s))
    for col, c in (("t_precompute_s", "#66ccee"), ("t_deform_s", "#ee6677")):
        v = s[col].astype(float).to_numpy()
        ax.bar(x, v, bottom=bottom, label=col.replace("t_", "").replace("_s", ""), color=c)
        bottom += v
    ax.set_xticks(x, s["method"], rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("seconds")
    ax.set_title("time per stage (the skeleton is shared and cached)")
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _plot_history(histories: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.5, 3.6))
    for label, h in histories.items():
        ax.semilogy([r["iteration"] for r in h], [max(r["eps"], 1e-16) for r in h], "o-", ms=3, label=label)
    ax.set_xlabel("iteration of (9)")
    ax.set_ylabel("ε = Σ|f| (log)")
    ax.set_title("self-intersection removal: ε per iteration")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=130)
    plt.close(fig)


def _panels(items: list, path: Path, vmax: float) -> None:
    """Meshes drawn side by side (viewed along −y, the bend axis), coloured by |f| per face.

    matplotlib sorts faces per panel, not per pixel: interpenetrating surfaces are drawn in an
    approximate order (fine for these shapes; the counts in the captions are exact).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import cm, colors

    ncol = 3
    nrow = int(np.ceil(len(items) / ncol))
    fig = plt.figure(figsize=(4.2 * ncol, 3.0 * nrow))
    norm = colors.Normalize(vmin=0.0, vmax=vmax)
    cmap = matplotlib.colormaps["viridis"]
    for k, it in enumerate(items):
        ax = fig.add_subplot(nrow, ncol, k + 1, projection="3d")
        V, F = it["V"], it["F"]
        fc = cmap(norm(it["face_value"])) if it.get("face_value") is not None else (0.8, 0.8, 0.8, 1.0)
        tri = ax.plot_trisurf(V[:, 0], V[:, 1], V[:, 2], triangles=F, linewidth=0, antialiased=False,
                              shade=it.get("face_value") is None, alpha=it.get("alpha", 1.0))
        if it.get("face_value") is not None:
            tri.set_facecolor(fc)
        if it.get("inner") is not None:  # the skeletal mesh drawn inside the (transparent) surface
            S = it["inner"]
            ax.plot_trisurf(S[:, 0], S[:, 1], S[:, 2], triangles=F, color="#cc3311", linewidth=0, shade=True)
        ax.view_init(elev=22, azim=-65)
        ax.set_box_aspect((1, 1, 1), zoom=1.6)
        lo, hi = V.min(0), V.max(0)
        c, r = (lo + hi) / 2, (hi - lo).max() / 2
        ax.set_xlim(c[0] - r, c[0] + r)
        ax.set_ylim(c[1] - r, c[1] + r)
        ax.set_zlim(c[2] - r, c[2] + r)
        ax.set_axis_off()
        ax.set_title(it["title"], fontsize=9)
    fig.colorbar(cm.ScalarMappable(norm=norm, cmap=cmap), ax=fig.axes, shrink=0.6, label="|f| (distance to the union of balls)")
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _fig13_panels(ok, results_dir: Path, out: Path) -> Path | None:
    arrays = {}
    for _, r in ok.iterrows():
        p = results_dir / "meshes" / f"{r['key']}.npz"
        if p.exists():
            with np.load(p) as z:
                arrays[r["method"]] = {k: z[k] for k in z.files}
    if not arrays:
        return None
    any_ = next(iter(arrays.values()))
    F, V0, Sd = any_["F"], any_["V0"], any_["Sd"]
    vmax = float(np.percentile(np.concatenate([np.abs(a["f"]) for a in arrays.values()]), 99)) or 1.0
    S0 = any_["S0"] if "S0" in any_ else None
    items = [{"title": "(a) rest mesh and its skeletal mesh", "V": V0, "F": F, "face_value": None, "alpha": 0.15,
              "inner": S0},
             {"title": "(b) deformed skeletal mesh S^d", "V": Sd, "F": F, "face_value": None}]
    for m in _order(arrays):
        a = arrays[m]
        row = ok[ok["method"] == m].iloc[0]
        items.append({"title": f"{m}: ε = {row['eps']:.3g}, {int(row['self_intersections'])} self-int.",
                      "V": a["V"], "F": F, "face_value": np.abs(a["f"])[F].mean(axis=1)})
    path = out / "fig13_panels.png"
    _panels(items, path, vmax)
    return path


# ---------------------------------------------------------------------------- the report
def build_report(results_dir: str | os.PathLike, out_dir: str | os.PathLike | None = None, *, paper: str | None = None) -> Path:
    """Merge the rows of ``results_dir`` and write the report into ``out_dir``; returns report.md."""
    results_dir = Path(results_dir)
    out = Path(out_dir) if out_dir else results_dir / "report"
    out.mkdir(parents=True, exist_ok=True)
    df = records.collect(results_dir)
    records.save_table(df, out)
    s = summary_table(df)
    failed = df[df["status"] != "ok"] if len(df) else df
    lines = [f"# skelbench report: {results_dir.name}", "",
             f"{len(df)} jobs: {int((df['status'] == 'ok').sum()) if len(df) else 0} ok, {len(failed)} failed. "
             "Every number below is read from the rows (`results.parquet`, `results.csv`).", ""]
    if paper == "fig13" and not s.empty:
        lines += ["## Fig. 13: ours beside the paper", "",
                  "ε = Σ|f| over the vertices with f the union of the balls of the *same* deformed skeletal mesh for "
                  "every method (the paper sums f; its values are positive, SPEC §1.7). Times: ours on this machine "
                  "(precompute + deform; the skeleton is extracted once and cached), the paper's on a 1.7 GHz Pentium 4.",
                  "", _md_table(fig13_table(df)), ""]
    if not s.empty:
        show = s.rename(columns={"self_intersections": "self-int.", "self_intersections_new": "new self-int."})
        lines += ["## All methods", "", _md_table(show), ""]
        _bar_eps(s, out / "eps.png")
        _bar_times(s, out / "times.png")
        lines += ["![ε per method](eps.png)", "", "![time per stage](times.png)", ""]
        if s[["shape", "pose"]].drop_duplicates().shape[0] > 1:
            piv = s.pivot_table(index="method", columns=["shape", "pose"], values="eps")
            piv.columns = [f"{a}/{b}" for a, b in piv.columns]
            lines += ["## ε by method and case", "", _md_table(piv.reset_index()), ""]
    histories = {}
    ok = df[df["status"] == "ok"] if len(df) else df
    for _, r in ok.iterrows():
        h = results_dir / "history" / f"{r['key']}.json"
        if h.exists():
            histories[f"{r['method']} ({r['shape']}/{r['pose']})"] = json.loads(h.read_text())
    if histories:
        _plot_history(histories, out / "evolution.png")
        lines += ["## Evolution (9): ε per iteration", "", "![ε per iteration](evolution.png)", ""]
        for label, h in histories.items():
            lines += [f"- {label}: ε {h[0]['eps']:.4g} → {h[-1]['eps']:.4g} in {len(h) - 1} iterations"
                      + (f", self-intersections {h[0].get('self_intersections')} → {h[-1].get('self_intersections')}"
                         if "self_intersections" in h[0] else "")]
        lines.append("")
    if paper == "fig13" and len(ok):
        panels = _fig13_panels(ok, results_dir, out)
        if panels is not None:
            lines += ["## Fig. 13-style panels (coloured by |f|)", "", f"![panels]({panels.name})", ""]
        mdir = out / "meshes"
        mdir.mkdir(exist_ok=True)
        for _, r in ok.iterrows():
            src = results_dir / "meshes" / f"{r['key']}.ply"
            if src.exists():
                shutil.copyfile(src, mdir / f"{r['method']}.ply")
        lines += ["Deformed meshes with |f| per vertex (PLY property `abs_f`): `meshes/<method>.ply`.", ""]
    if len(failed):
        lines += ["## Failed jobs", "", _md_table(failed[["method", "shape", "pose", "error"]]), ""]
    if len(df):
        prov = df.iloc[0]
        lines += ["## Provenance", "", f"- commit `{prov['git_commit']}`", f"- machine {prov['machine']}",
                  f"- versions `{prov['versions']}`", ""]
    return write_text_atomic(out / "report.md", "\n".join(lines))


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(prog="skelbench-report", description="Merge a sweep's rows into tables, plots and report.md.")
    ap.add_argument("results_dir", help="the sweep's results_dir (it holds rows/)")
    ap.add_argument("--out", default=None, help="output folder (default RESULTS_DIR/report)")
    ap.add_argument("--paper", default=None, choices=["fig13"], help="add the paper's values and figures")
    a = ap.parse_args(argv)
    if not (Path(a.results_dir) / "rows").is_dir():
        raise SystemExit(f"skelbench-report: error: {a.results_dir} has no rows/ folder; give a sweep's results_dir")
    print(f"report: {build_report(a.results_dir, a.out, paper=a.paper)}")


if __name__ == "__main__":
    main()


def render(ax, V: np.ndarray, F: np.ndarray, *, azim: float = 0.0, elev: float = 10.0, color=(0.75, 0.78, 0.85),
           face_value: np.ndarray | None = None, vmax: float | None = None) -> None:
    """Draw a shaded mesh on a 2D matplotlib axis: orthographic view, back faces culled, faces
    painted far to near (fast enough for 350K triangles; exact for non-intersecting surfaces)."""
    from matplotlib.collections import PolyCollection

    a, e = np.deg2rad(azim), np.deg2rad(elev)
    # camera looks along −d; screen axes r (right) and u (up); y is up in the scene
    d = np.array([np.sin(a) * np.cos(e), np.sin(e), np.cos(a) * np.cos(e)])
    r = np.array([np.cos(a), 0.0, -np.sin(a)])
    u = np.cross(d, r)
    P = np.stack([V @ r, V @ u, V @ d], axis=1)
    T = P[F]
    n = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
    front = n @ d > 0
    order = np.argsort(T[front, :, 2].mean(axis=1))
    light = np.clip(n[front] @ (d + 0.5 * u) / np.linalg.norm(d + 0.5 * u), 0.0, 1.0)[order]
    if face_value is not None:
        import matplotlib

        cmap = matplotlib.colormaps["viridis"]
        base = cmap(np.clip(face_value[front][order] / (vmax or face_value.max() or 1.0), 0, 1))[:, :3]
    else:
        base = np.tile(color, (len(order), 1))
    shade = base * (0.35 + 0.65 * light[:, None])
    pc = PolyCollection(T[front][order][:, :, :2], facecolors=shade, edgecolors="none", antialiased=False)
    ax.add_collection(pc)
    lo, hi = P[:, :2].min(0), P[:, :2].max(0)
    c, h = (lo + hi) / 2, (hi - lo).max() / 2 * 1.05
    ax.set_xlim(c[0] - h, c[0] + h)
    ax.set_ylim(c[1] - h, c[1] + h)
    ax.set_aspect("equal")
    ax.set_axis_off()
