"""The Markdown report of benchmarks/reliability.py (docs/reliability.md's figures):
one table per case from the report dictionary it writes to reliability.json."""
from __future__ import annotations


def _fmt(value, unit: str = "") -> str:
    if value is None:
        return "–"
    return f"{value}{unit}"


def _status(row: dict) -> str:
    if row.get("status") == "ok":
        return ""
    text = row.get("status", "?")
    if row.get("message"):
        text += f": {row['message']}"
    if row.get("timeout_s"):
        text += f" after {row['timeout_s']} s"
    return text.replace("|", "\\|")


def markdown(report: dict) -> str:
    m = report["machine"]
    runs: dict[tuple, list[dict]] = {}
    for case, run in report["runs"].items():
        runs.setdefault((run["command"], run.get("commit") or "?"), []).append({"case": case, **run})
    measured = "; ".join(
        f"case{'s' if len(group) > 1 else ''} {', '.join(r['case'] for r in group)} by `{command}` at commit "
        f"{commit} (the work tree as it was), {min(r['started'] for r in group)[:16]} to "
        f"{max(r['finished'] for r in group)[11:16]}"
        for (command, commit), group in runs.items())
    out = ["# Reliability figures", "", f"Measured: {measured}.",
           f"Machine: {m.get('cores')} cores ({m.get('cpu', '?')}), {m.get('memory_gib', '?')} GiB, "
           f"{m.get('device', '?')} ({m.get('driver', '?')}), Python {m.get('python')}, numpy {m.get('numpy')}, "
           f"imageio-ffmpeg {m.get('imageio_ffmpeg') or 'not installed'}; "
           "the cores are shared with other work, so times are indicative. Every figure comes from a fresh "
           "process reading /proc/self/status: RSS = VmRSS (resident now), peak = VmHWM. MiB throughout.", ""]
    cases = report["cases"]
    if "a" in cases:
        out += ["## a. `auto` tessellation at extreme settings (96×72, one sphere)", "",
                "| case | triangles | grid | reason | load s | render s | peak MiB | status |", "|---|---|---|---|---|---|---|---|"]
        for r in cases["a"]:
            grid = "×".join(str(g) for g in r.get("grid", [])) if r.get("grid") and None not in r["grid"] else "–"
            out.append(f"| {r['case']} | {_fmt(r.get('triangles'))} | {grid} | {_fmt(r.get('reason'))} | "
                       f"{_fmt(r.get('load_s'))} | {_fmt(r.get('render_s'))} | {_fmt(r.get('peak_mib'))} | {_status(r)} |")
        out.append("")
    if "b" in cases:
        r = cases["b"][0]
        out += ["## b. Memory given back: one Renderer, a [4096, 2048] sphere (16.8 M triangles), then small renders", "",
                "| before (after one small render) | after the big render | peak | after 13 small renders | after close() | close() − before | status |",
                "|---|---|---|---|---|---|---|",
                f"| {_fmt(r.get('before_mib'))} | {_fmt(r.get('after_big_mib'))} | {_fmt(r.get('peak_mib'))} | "
                f"{_fmt(r.get('after_small_renders_mib'))} | {_fmt(r.get('after_close_mib'))} | "
                f"{_fmt(r.get('close_minus_before_mib'))} | {_status(r)} |", "",
                f"The process before creating the Renderer: {_fmt(r.get('baseline_mib'))} MiB; the big render took "
                f"{_fmt(r.get('big_render_s'))} s. Target: after close() within 100 MiB of before.", ""]
    if "c" in cases:
        out += ["## c. Many small objects (spheres [8, 4], 64 triangles each, 512×512)", "",
                "Median of the timed processes (each: load_scene, Renderer(), one render), after one untimed "
                "process that warmed the pipeline cache. Target: 10k objects load + first frame ≤ 2 s.", "",
                "| objects | scene file | load s | Renderer() s | first frame s | load + first frame s | peak MiB | runs | status |",
                "|---|---|---|---|---|---|---|---|---|"]
        for r in cases["c"]:
            out.append(f"| {r['objects']:,} | {r['scene_bytes'] / 2**20:.2f} MiB | {_fmt(r.get('load_s'))} | "
                       f"{_fmt(r.get('renderer_s'))} | {_fmt(r.get('first_frame_s'))} | "
                       f"{_fmt(r.get('load_plus_first_frame_s'))} | {_fmt(r.get('peak_mib'))} | {r['runs']} | {_status(r)} |")
        out.append("")
    if "d" in cases:
        tile = next((r["tile"] for r in cases["d"] if r.get("tile")), None)
        out += ["## d. The exact reference at large sizes (a torus, R = 1 or 0.05)", "",
                f"`write_reference_png` traces {tile}×{tile} px tiles and holds one band of {tile} rows of 8-bit "
                "pixels (W × " f"{tile} × 3 bytes: 12 MiB at 16384 wide) plus one tile's work.", "",
                "| size | torus R | path | seconds | peak MiB | PNG MiB | status |", "|---|---|---|---|---|---|---|"]
        for r in cases["d"]:
            out.append(f"| {r['size']}² | {r['torus_R']} | `{r['path']}` | {_fmt(r.get('seconds'))} | "
                       f"{_fmt(r.get('peak_mib'))} | {_fmt(r.get('png_mib'))} | {_status(r)} |")
        out.append("")
    if "e" in cases:
        out += ["## e. RSS while a long animation is written (a torus and a flag, re-tessellated every frame)", "",
                "RSS sampled after the given number of frames; growth = RSS at the last sample − RSS after frame 10; "
                "late growth = the same over the last 60 % of the frames. "
                "ffmpeg (MP4) runs in its own process: its peak is the last column. `gif-pillow-list` is how GIFs "
                "were written before: every frame kept in a list and saved by Pillow at the end.", "",
                "| output | size | frames | ms/frame | RSS at frames (MiB) | growth MiB | late growth MiB | peak MiB | ffmpeg peak MiB | file MiB | status |",
                "|---|---|---|---|---|---|---|---|---|---|---|"]
        for r in cases["e"]:
            samples = ", ".join(f"{s['frames']}: {s['rss_mib']}" for s in r.get("samples", []))
            child = r.get("child_peak_mib") if r["kind"] == "mp4" else None
            size = "×".join(str(v) for v in r["size"]) if r.get("size") else "–"
            out.append(f"| {r['kind']} | {size} | {_fmt(r.get('frames'))} | {_fmt(r.get('ms_per_frame'))} | {samples or '–'} | "
                       f"{_fmt(r.get('rss_growth_after_frame_10_mib'))} | {_fmt(r.get('rss_growth_last_60_percent_mib'))} | "
                       f"{_fmt(r.get('peak_mib'))} | {_fmt(child)} | "
                       f"{_fmt(r.get('output_mib'))} | {_status(r)} |")
        out.append("")
    return "\n".join(out)
