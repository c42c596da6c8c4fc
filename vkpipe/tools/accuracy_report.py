"""What an accuracy sweep's rows become: the Pareto front and proof, the CSV
table, the chart and the summary's table (docs/accuracy.md)."""
from __future__ import annotations

import csv
import math
import os
from pathlib import Path
from typing import Iterable, Sequence

from ..imageio import write_atomically
from ..shading import MODELS
from .accuracy_sweep import FIELDS, FRONT_FACTOR, SHADINGS, SILHOUETTE_SLACK_PX
from .tables import write_csv as _write_table


def pareto_front(xs: Sequence[float], ys: Sequence[float]) -> list[int]:
    """Indices of the points no other point beats in both x and y (smaller is better),
    sorted by x."""
    order = sorted(range(len(xs)), key=lambda k: (xs[k], ys[k]))
    front, best = [], math.inf
    for k in order:
        if ys[k] < best:
            front.append(k)
            best = ys[k]
    return front


def proof(rows: Sequence[dict], *, metric: str = "mean_abs") -> list[dict]:
    """Per scene, shading and tolerance (samples = 1): auto against the cheapest fixed
    or grid point reaching auto's error or lower, and the silhouette bound."""
    out = []
    autos = ("auto",)
    keys = sorted({(r["scene"], r["shading"], r["kind"]) for r in rows if r["kind"] in autos and r["samples"] == 1},
                  key=lambda k: (k[0], SHADINGS.index(k[1]) if k[1] in SHADINGS else 9, autos.index(k[2])))
    for scene, shading, kind in keys:
        same = [r for r in rows if r["scene"] == scene and r["shading"] == shading and r["samples"] == 1]
        fixed = [r for r in same if r["kind"] in ("fixed", "grid")]
        silhouettes = {r["tolerance"]: r["silhouette_px"] for r in rows
                       if r["scene"] == scene and r["kind"] == kind and r["samples"] == 1
                       and r["silhouette_px"] is not None}
        for auto in sorted((r for r in same if r["kind"] == kind), key=lambda r: -r["tolerance"]):
            reach = [r for r in fixed if r[metric] <= auto[metric]]
            best = min(reach, key=lambda r: r["triangles"]) if reach else None
            ratio = auto["triangles"] / best["triangles"] if best and best["triangles"] else None
            sil = silhouettes.get(auto["tolerance"])
            tol = auto["tolerance"]
            out.append({
                "scene": scene, "shading": shading, "kind": kind, "tolerance": tol,
                "auto_triangles": auto["triangles"], "auto_error": auto[metric],
                "fixed_triangles": best["triangles"] if best else None,
                "fixed_grid": f"{best['m']}x{best['n']}" if best else None,
                "fixed_error": best[metric] if best else None,
                "ratio": ratio, "front_ok": ratio is None or ratio <= FRONT_FACTOR,
                "silhouette_px": sil,
                "bound_ok": None if sil is None else sil <= tol + SILHOUETTE_SLACK_PX,
                "estimated_error_px": auto["estimated_error_px"],
            })
    return out



def write_csv(rows: Iterable[dict], path: str | os.PathLike) -> Path:
    """The sweep's rows as CSV, one column per FIELDS entry."""
    return _write_table(rows, path, FIELDS)


def read_csv(path: Path) -> list[dict]:
    """Rows written by write_csv, numbers parsed back."""
    ints = {"samples", "triangles", "frames", "mismatched_px"}
    out = []
    with open(path, newline="") as handle:
        for raw in csv.DictReader(handle):
            row: dict = {}
            for k, v in raw.items():
                if v == "":
                    row[k] = None
                elif k in ints:
                    row[k] = int(v)
                elif k in ("scene", "kind", "shading", "m", "n"):
                    row[k] = v
                else:
                    row[k] = float(v)
            out.append(row)
    return out



_FLOOR = 1e-3   # levels: where a zero error is drawn on the log axis


def write_chart(rows: Sequence[dict], path: Path, *, title: str = "") -> Path:
    """Two panels: mean error against frame time and against triangles, log axes;
    one colour per shading, circles 1 sample, squares 4 (MSAA), filled 1 sample,
    hollow 4; stars auto (labelled with the tolerance); the Pareto front over
    all timed points."""
    from ..extras import pyplot

    plt = pyplot(purpose="vkpipe bench (charts)")
    from matplotlib.ticker import NullFormatter

    timed = [r for r in rows if r["kind"] in ("fixed", "auto") and r["frame_ms"] is not None]
    fig, axes = plt.subplots(1, 2, figsize=(11.5, 4.6), dpi=80)
    for ax, xkey, xlabel in ((axes[0], "frame_ms", "frame time (ms, median)"),
                             (axes[1], "triangles", "triangles")):
        pts = [r for r in timed if r[xkey]]
        ys = [max(r["mean_abs"] * 255.0, _FLOOR) for r in pts]
        xs = [float(r[xkey]) for r in pts]
        for shading in [s for s in SHADINGS if any(r["shading"] == s for r in pts)]:
            colour = MODELS[shading].chart_colour if shading in MODELS else "grey"
            for samples, marker in ((1, "o"), (4, "s")):
                for kind in ("fixed", "auto"):
                    sel = [k for k, r in enumerate(pts) if r["shading"] == shading and r["samples"] == samples
                           and r["kind"] == kind]
                    if not sel:
                        continue
                    order = sorted(sel, key=lambda k: (pts[k]["triangles"], xs[k]))
                    if kind == "fixed":
                        ax.plot([xs[k] for k in order], [ys[k] for k in order], marker=marker, ms=4,
                                lw=0.8, color=colour, alpha=0.75, mfc=colour if samples == 1 else "white",
                                label=f"{shading} x{samples} fixed")
                    else:
                        ax.plot([xs[k] for k in order], [ys[k] for k in order], marker="*", ms=11, lw=0,
                                color=colour, mec="black", mew=0.6,
                                mfc=colour if samples == 1 else "white", label=f"{shading} x{samples} {kind}")
                        for k in order:
                            ax.annotate(f"{pts[k]['tolerance']:g}", (xs[k], ys[k]), textcoords="offset points",
                                        xytext=(4, 3), fontsize=6.5, color=colour)
        front = pareto_front(xs, ys)
        if front:
            fx = [xs[k] for k in front]
            fy = [ys[k] for k in front]
            ax.step(fx, fy, where="post", color="black", lw=1.1, ls="--", label="Pareto front", zorder=0)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.yaxis.set_minor_formatter(NullFormatter())
        ax.set_xlabel(xlabel)
        ax.set_ylabel("mean abs error vs exact reference (8-bit levels)")
        ax.grid(True, which="both", lw=0.3, alpha=0.5)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="center right", fontsize=7, frameon=False)
    fig.suptitle(title, fontsize=10)
    fig.tight_layout(rect=(0, 0, 0.84, 1))
    try:
        return write_atomically(path, lambda handle: fig.savefig(handle, format="png", dpi=80))
    finally:
        plt.close(fig)



def proof_markdown(table: Sequence[dict]) -> str:
    lines = ["| scene | shading | tol px | auto triangles | auto mean err (levels) | cheapest fixed ≤ err "
             "| its triangles | auto / fixed | ≤ 1.25 | silhouette px | ≤ tol |",
             "|---|---|---:|---:|---:|---|---:|---:|:-:|---:|:-:|"]
    for r in table:
        lines.append("| {scene} | {shading} | {tol:g} | {at:,} | {ae:.3f} | {fg} | {ft} | {ratio} | {fo} | {sil} | {bo} |".format(
            scene=r["scene"], shading=r["shading"], tol=r["tolerance"], at=r["auto_triangles"],
            ae=r["auto_error"] * 255.0, fg=r["fixed_grid"] or "none reaches it",
            ft=f"{r['fixed_triangles']:,}" if r["fixed_triangles"] else "—",
            ratio=f"{r['ratio']:.2f}" if r["ratio"] is not None else "—",
            fo="✓" if r["front_ok"] else "✗",
            sil="—" if r["silhouette_px"] is None else f"{r['silhouette_px']:.3f}",
            bo="—" if r["bound_ok"] is None else ("✓" if r["bound_ok"] else "✗")))
    return "\n".join(lines) + "\n"

