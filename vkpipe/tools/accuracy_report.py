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
from .accuracy_sweep import FIELDS, FORWARD, FRONT_FACTOR, SHADINGS, SILHOUETTE_SLACK_PX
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


def path_of(row: dict) -> str:
    """The row's shading path (rows written before the path column: forward)."""
    return row.get("path") or FORWARD


def proof(rows: Sequence[dict], *, metric: str = "mean_abs") -> list[dict]:
    """Per scene, shading, path and tolerance (samples = 1): auto against the cheapest
    fixed or grid point of the same path reaching auto's error or lower, and the
    silhouette bound."""
    out = []
    autos = ("auto",)
    keys = sorted({(r["scene"], r["shading"], path_of(r), r["kind"]) for r in rows
                   if r["kind"] in autos and r["samples"] == 1},
                  key=lambda k: (k[0], SHADINGS.index(k[1]) if k[1] in SHADINGS else 9, k[2] != FORWARD,
                                 autos.index(k[3])))
    for scene, shading, path, kind in keys:
        same = [r for r in rows if r["scene"] == scene and r["shading"] == shading and r["samples"] == 1
                and path_of(r) == path]
        fixed = [r for r in same if r["kind"] in ("fixed", "grid")]
        silhouettes = {r["tolerance"]: r["silhouette_px"] for r in same
                       if r["kind"] == kind and r["silhouette_px"] is not None}
        for auto in sorted((r for r in same if r["kind"] == kind), key=lambda r: -r["tolerance"]):
            reach = [r for r in fixed if r[metric] <= auto[metric]]
            best = min(reach, key=lambda r: r["triangles"]) if reach else None
            ratio = auto["triangles"] / best["triangles"] if best and best["triangles"] else None
            sil = silhouettes.get(auto["tolerance"])
            tol = auto["tolerance"]
            out.append({
                "scene": scene, "shading": shading, "path": path, "kind": kind, "tolerance": tol,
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



def _grid(row: dict) -> str:
    return f"{row['m']}x{row['n']}" if row.get("m") else "its own"     # a mesh has no grid


def _deferred_scenes(rows: Sequence[dict]) -> list[str]:
    """The scenes of which the deferred path shaded some object (rows from before the
    deferred_objects column count as shaded)."""
    return list(dict.fromkeys(r["scene"] for r in rows if path_of(r) == "deferred"
                              and r.get("deferred_objects") != 0))


def triangles_to_reach(rows: Sequence[dict], level: float = 0.5 / 255.0, *, shading: str = "phong",
                       metric: str = "mean_abs") -> list[dict]:
    """Per scene and path: the fewest triangles of any fixed or grid point (samples = 1,
    ``shading``) whose error is at most ``level``, and the grid that has them; then the
    forward ÷ deferred ratio of those counts (the Pareto front's crossing of ``level``).
    Scenes where the deferred path shaded no object (meshes, formulas) are left out."""
    out = []
    for scene in _deferred_scenes(rows):
        entry: dict = {"scene": scene, "level": level}
        for path in dict.fromkeys(path_of(r) for r in rows if r["scene"] == scene):
            pts = [r for r in rows if r["scene"] == scene and path_of(r) == path and r["shading"] == shading
                   and r["samples"] == 1 and r["kind"] in ("fixed", "grid")]
            if not pts:
                continue
            reach = [r for r in pts if r[metric] is not None and r[metric] <= level]
            best = min(reach, key=lambda r: (r["triangles"], r[metric])) if reach else None
            finest = max(pts, key=lambda r: r["triangles"])
            entry[path] = {"triangles": best["triangles"] if best else None,
                           "grid": _grid(best) if best else None,
                           "error": best[metric] if best else None,
                           "points": len(pts), "finest_error": finest[metric],
                           "finest_triangles": finest["triangles"]}
        f, d = entry.get(FORWARD, {}).get("triangles"), entry.get("deferred", {}).get("triangles")
        entry["ratio"] = f / d if f and d else None
        if FORWARD in entry and "deferred" in entry:
            out.append(entry)
    return out


def same_tessellation(rows: Sequence[dict], *, shading: str = "phong", metric: str = "mean_abs") -> list[dict]:
    """Per scene: the fixed and grid points (samples = 1) rendered by both paths at the same
    [M, N], how many of them the deferred path's error is at most forward's, and the largest
    deferred ÷ forward error."""
    out = []
    for scene in _deferred_scenes(rows):
        pts = [r for r in rows if r["scene"] == scene and r["shading"] == shading and r["samples"] == 1
               and r["kind"] in ("fixed", "grid")]
        forward = {(r["m"], r["n"]): r for r in pts if path_of(r) == FORWARD}
        pairs = [(forward[(r["m"], r["n"])], r) for r in pts
                 if path_of(r) == "deferred" and (r["m"], r["n"]) in forward]
        if not pairs:
            continue
        ratios = [d[metric] / f[metric] if f[metric] else (1.0 if d[metric] == 0 else math.inf)
                  for f, d in pairs]
        worst = max(range(len(pairs)), key=lambda k: ratios[k])
        out.append({"scene": scene, "pairs": len(pairs),
                    "deferred_not_worse": sum(1 for f, d in pairs if d[metric] <= f[metric]),
                    "worst_ratio": ratios[worst],
                    "worst_grid": _grid(pairs[worst][0]),
                    "worst_forward": pairs[worst][0][metric], "worst_deferred": pairs[worst][1][metric]})
    return out


def write_csv(rows: Iterable[dict], path: str | os.PathLike) -> Path:
    """The sweep's rows as CSV, one column per FIELDS entry."""
    return _write_table(rows, path, FIELDS)


def read_csv(path: Path) -> list[dict]:
    """Rows written by write_csv, numbers parsed back."""
    ints = {"samples", "triangles", "frames", "mismatched_px", "deferred_objects"}
    out = []
    with open(path, newline="") as handle:
        for raw in csv.DictReader(handle):
            row: dict = {}
            for k, v in raw.items():
                if v == "":
                    row[k] = None
                elif k in ints:
                    row[k] = int(v)
                elif k in ("scene", "kind", "shading", "path", "m", "n"):
                    row[k] = v
                else:
                    row[k] = float(v)
            out.append(row)
    return out



_FLOOR = 1e-3   # levels: where a zero error is drawn on the log axis
DEFERRED_COLOUR = "#c2255c"   # the deferred path's series (any shading), beside forward's model colours
REACH_LEVEL = 0.5             # levels: the error the chart marks and triangles_to_reach measures at


def write_chart(rows: Sequence[dict], path: Path, *, title: str = "") -> Path:
    """Two panels: mean error against frame time and against triangles, log axes;
    one colour per shading, circles 1 sample, squares 4 (MSAA), filled 1 sample,
    hollow 4; the deferred path (rows whose path is "deferred") in its own colour
    with diamonds; stars auto (labelled with the tolerance); the Pareto front over
    all timed points of each path (forward dashed black, deferred dotted in its
    colour); a grey line at 0.5 levels."""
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
        paths = list(dict.fromkeys(path_of(r) for r in pts))
        for route in paths:
            for shading in [s for s in SHADINGS if any(r["shading"] == s and path_of(r) == route for r in pts)]:
                deferred = route != FORWARD
                colour = DEFERRED_COLOUR if deferred else (MODELS[shading].chart_colour if shading in MODELS
                                                           else "grey")
                name = f"{shading} {route}" if deferred else shading
                for samples, marker in ((1, "D" if deferred else "o"), (4, "s")):
                    for kind in ("fixed", "auto"):
                        sel = [k for k, r in enumerate(pts) if r["shading"] == shading and r["samples"] == samples
                               and r["kind"] == kind and path_of(r) == route]
                        if not sel:
                            continue
                        order = sorted(sel, key=lambda k: (pts[k]["triangles"], xs[k]))
                        if kind == "fixed":
                            ax.plot([xs[k] for k in order], [ys[k] for k in order], marker=marker,
                                    ms=3.5 if deferred else 4, lw=0.8, color=colour, alpha=0.75,
                                    mfc=colour if samples == 1 else "white", label=f"{name} x{samples} fixed")
                        else:
                            ax.plot([xs[k] for k in order], [ys[k] for k in order], marker="*", ms=11, lw=0,
                                    color=colour, mec="black", mew=0.6,
                                    mfc=colour if samples == 1 else "white", label=f"{name} x{samples} {kind}")
                            for k in order:
                                ax.annotate(f"{pts[k]['tolerance']:g}", (xs[k], ys[k]), textcoords="offset points",
                                            xytext=(4, 3), fontsize=6.5, color=colour)
        for route in paths:
            on = [k for k, r in enumerate(pts) if path_of(r) == route]
            front = [on[k] for k in pareto_front([xs[k] for k in on], [ys[k] for k in on])]
            if front:
                deferred = route != FORWARD
                ax.step([xs[k] for k in front], [ys[k] for k in front], where="post",
                        color=DEFERRED_COLOUR if deferred else "black", lw=1.1, ls=":" if deferred else "--",
                        label=f"Pareto front, {route}" if len(paths) > 1 else "Pareto front", zorder=0)
        ax.axhline(REACH_LEVEL, color="grey", lw=0.7, alpha=0.6, zorder=0)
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
            scene=r["scene"], tol=r["tolerance"], at=r["auto_triangles"],
            shading=r["shading"] if r.get("path", FORWARD) == FORWARD else f"{r['shading']}, {r['path']}",
            ae=r["auto_error"] * 255.0, fg=r["fixed_grid"] or "none reaches it",
            ft=f"{r['fixed_triangles']:,}" if r["fixed_triangles"] else "—",
            ratio=f"{r['ratio']:.2f}" if r["ratio"] is not None else "—",
            fo="✓" if r["front_ok"] else "✗",
            sil="—" if r["silhouette_px"] is None else f"{r['silhouette_px']:.3f}",
            bo="—" if r["bound_ok"] is None else ("✓" if r["bound_ok"] else "✗")))
    return "\n".join(lines) + "\n"


def reach_markdown(table: Sequence[dict]) -> str:
    """triangles_to_reach's table."""
    if not table:
        return ""
    lines = [f"| scene | forward: triangles to ≤ {table[0]['level'] * 255:g} levels | grid | deferred: triangles "
             "| grid | forward ÷ deferred | ≥ 2 |", "|---|---:|---|---:|---|---:|:-:|"]
    for e in table:
        f, d = e["forward"], e["deferred"]

        def cell(x):
            if x["triangles"] is None:
                return (f"none of {x['points']} (finest {x['finest_triangles']:,}: "
                        f"{x['finest_error'] * 255:.3f})"), "—"
            return f"{x['triangles']:,}", x["grid"]
        (ft, fg), (dt, dg) = cell(f), cell(d)
        ratio = "—" if e["ratio"] is None else f"{e['ratio']:.1f}"
        ok = "—" if e["ratio"] is None else ("✓" if e["ratio"] >= 2.0 else "✗")
        if e["ratio"] is None and d["triangles"] is not None and f["triangles"] is None:
            ratio, ok = f"> {f['finest_triangles'] / d['triangles']:.1f}", "✓"
        lines.append(f"| {e['scene']} | {ft} | {fg} | {dt} | {dg} | {ratio} | {ok} |")
    return "\n".join(lines) + "\n"


def same_tessellation_markdown(table: Sequence[dict]) -> str:
    """same_tessellation's table."""
    if not table:
        return ""
    lines = ["| scene | grids by both paths | deferred error ≤ forward's | largest deferred ÷ forward "
             "| at | forward / deferred error there (levels) |", "|---|---:|---:|---:|---|---|"]
    for e in table:
        lines.append(f"| {e['scene']} | {e['pairs']} | {e['deferred_not_worse']} | {e['worst_ratio']:.2f} "
                     f"| {e['worst_grid']} | {e['worst_forward'] * 255:.3f} / {e['worst_deferred'] * 255:.3f} |")
    return "\n".join(lines) + "\n"

