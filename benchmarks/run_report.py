"""The Markdown report of benchmarks/run.py (latest.md) and the README tables it updates."""
from __future__ import annotations

import sys
import time
from pathlib import Path

from common import WORKLOADS  # benchmarks/peers/, put on sys.path by run.py

HERE = Path(__file__).resolve().parent
PEER_LABELS = {
    "vkpipe": "vkpipe (Vulkan, lavapipe; the scene's path, default auto)",
    "vkpipe-forward": "vkpipe, path = forward",
    "vkpipe-deferred": "vkpipe, path = deferred",
    "moderngl": "moderngl, EGL on GL llvmpipe (uniforms, d32f)",
    "moderngl-const": "moderngl, constants in GLSL, one-sided, d24",
    "wgpu": "wgpu-py on lavapipe",
}
SHORT_NAMES = {"vkpipe": "vkpipe", "vkpipe-forward": "vkpipe forward", "vkpipe-deferred": "vkpipe deferred",
               "moderngl": "moderngl", "moderngl-const": "moderngl-const", "wgpu": "wgpu"}
VKPIPE_ENTRIES = ("vkpipe", "vkpipe-forward", "vkpipe-deferred")
# The speed targets: vkpipe's ratio to a peer must be at most this.
TARGET_RATIO = 0.9
# Against the strongest moderngl program (peers/moderngl_const_peer.py): W2 and W3 only (W1's
# is "no slower than before", a --baseline ratio).
PEER_TARGETS = {"moderngl-const": {"w2": 0.7, "w3": 0.8}}


def target(peer: str, workload: str) -> float | None:
    """vkpipe ÷ peer must be at most this on the workload (None: no target)."""
    if peer.startswith("vkpipe"):
        return None
    if peer in PEER_TARGETS:
        return PEER_TARGETS[peer].get(workload)
    return TARGET_RATIO
COLD_TARGET_S = 0.25


def log(message: str) -> None:
    print(f"[bench {time.strftime('%H:%M:%S')}] {message}", file=sys.stderr, flush=True)


def fmt_ms(summary: dict) -> str:
    if not summary.get("available"):
        return "unavailable"
    return f"**{summary['median_ms']:.2f}** ({summary['min_ms']:.2f}–{summary['max_ms']:.2f})"


def markdown(report: dict) -> str:
    peers, workloads = report["peers"], report["workloads"]
    res, cold = report["results"], report["cold"]
    lines = [f"# vkpipe benchmark — {report['environment']['date']}", ""]
    env = report["environment"]
    lines.append(f"{env['cpu']} ({env['cores']} cores, {'/'.join(env['cpu_simd']) or 'no AVX2'}), "
                 f"Python {env['python']}, Mesa {env['mesa']} (Debian {env['debian_packages'].get('mesa-vulkan-drivers')}), "
                 f"LLVM {env['llvm']}; "
                 f"load average {report['load_average_start']} → {report['load_average_end']}. "
                 f"Mode: {report['mode']}, {report['rounds']} round(s) per workload, "
                 f"peers interleaved in fresh processes.")
    lines += ["", "Packages: " + ", ".join(f"{k} {v}" for k, v in env["python_packages"].items() if v) + "."]
    lines += ["", "Frame ms: median of the per-process medians (min–max over every timed frame); "
                  "frames × processes per peer: " + ", ".join(
                      f"{w.upper()} {report['frames'][w][0]} (+{report['frames'][w][1]} warm-up) × {report['rounds']}"
                      for w in workloads) + ".", ""]
    header = "| peer | " + " | ".join(f"{w.upper()} {WORKLOADS[w].name} ms" for w in workloads)
    header += " | W1 cold s | peak RSS MiB, median (" + " / ".join(w.upper() for w in workloads) + ") |"
    lines += [header, "|---" * (len(workloads) + 3) + "|"]
    for peer in peers:
        row = [PEER_LABELS.get(peer, peer)]
        for w in workloads:
            row.append(fmt_ms(res[w][peer]))
        c = cold.get(peer)
        row.append(f"{c['median_s']:.3f}" if c and c.get("available") else
                   ("unavailable" if c else "–"))
        row.append(" / ".join(f"{res[w][peer]['peak_rss_mib']:.0f}" if res[w][peer].get("available")
                              else "–" for w in workloads))
        lines.append("| " + " | ".join(row) + " |")
    if "vkpipe" in peers and len(peers) > 1:
        lines += ["", f"vkpipe ÷ peer (same run; the speed target is ≤ {TARGET_RATIO}; "
                      "< 1 means vkpipe is faster):", ""]
        lines += ["| vkpipe ÷ | " + " | ".join(w.upper() for w in workloads) + " | W1 cold | W2 RSS |",
                  "|---" * (len(workloads) + 3) + "|"]
        others = [p for p in peers if p not in VKPIPE_ENTRIES]
        for peer in others:
            # The targets are against other renderers; against vkpipe's own earlier revision
            # (--baseline) the ratio is a before/after figure, with no mark.
            targeted = not peer.startswith("vkpipe@")
            row = [PEER_LABELS.get(peer, peer)]
            for w in workloads:
                ratio = report["ratios"][w].get(peer)
                goal = target(peer, w)
                mark = (" ✓" if ratio <= goal else " ✗") if goal is not None and ratio is not None else ""
                row.append("–" if ratio is None else f"{ratio:.2f}{mark}")
            ratio = report["ratios"]["cold"].get(peer)
            row.append("–" if ratio is None else f"{ratio:.2f}")
            ratio = report["ratios"]["w2_rss"].get(peer)
            mark = (" ✓" if ratio <= 1.0 else " ✗") if targeted and ratio is not None else ""
            row.append("–" if ratio is None else f"{ratio:.2f}{mark}")
            lines.append("| " + " | ".join(row) + " |")
        lines += ["", "The same ratio per round (vkpipe's process ÷ the peer's process of the same round), "
                      "and in CPU time per frame (user + system, all threads; less disturbed by other "
                      "load on the machine than wall time):", "",
                  "| vkpipe ÷ | " + " | ".join(f"{w.upper()} per round" for w in workloads) + " | "
                  + " | ".join(f"{w.upper()} CPU" for w in workloads) + " |",
                  "|---" * (2 * len(workloads) + 1) + "|"]
        for peer in others:
            row = [PEER_LABELS.get(peer, peer)]
            for w in workloads:
                per = report["ratios"]["per_round"].get(w, {}).get(peer)
                row.append("–" if not per else ", ".join(f"{x:.2f}" for x in per))
            for w in workloads:
                ratio = report["ratios"]["cpu"].get(w, {}).get(peer)
                row.append("–" if ratio is None else f"{ratio:.2f}")
            lines.append("| " + " | ".join(row) + " |")
    others = [p for p in peers if p not in VKPIPE_ENTRIES]
    if others and len(others) < len(peers):
        lines += entries_table(report, workloads, others)
        lines += ["", "CPU ms per frame: " + "; ".join(
            f"{SHORT_NAMES.get(p, p)} " + " / ".join(
                f"{res[w][p]['cpu_ms_per_frame']:.1f}" if res[w][p].get("available") else "–" for w in workloads)
            for p in peers) + f" ({' / '.join(w.upper() for w in workloads)})."]
    if "vkpipe" in cold and cold["vkpipe"].get("available"):
        mark = "✓" if cold["vkpipe"]["median_s"] <= COLD_TARGET_S else "✗"
        lines += ["", f"vkpipe cold start (`vkpipe render` CLI → PNG): median {cold['vkpipe']['median_s']:.3f} s "
                      f"of {len(cold['vkpipe']['runs_s'])} (target ≤ {COLD_TARGET_S} s {mark}); "
                      f"API script: {cold.get('vkpipe-api', {}).get('median_s', float('nan')):.3f} s."]
    unavailable = [(w, p, res[w][p]["reason"]) for w in workloads for p in peers
                   if not res[w][p].get("available")]
    unavailable += [("cold", p, c["reason"]) for p, c in cold.items() if not c.get("available")]
    if unavailable:
        lines += ["", "Unavailable:"] + [f"- {p} on {w}: {reason}" for w, p, reason in unavailable]
    if any(p in VKPIPE_ENTRIES for p in peers):
        vk_lines = []
        for entry in [p for p in peers if p in VKPIPE_ENTRIES]:
            for w in workloads:
                extra = res[w][entry].get("extra")
                if extra:
                    vk_lines.append(f"- {SHORT_NAMES[entry]}, {w.upper()}: " + ", ".join(
                        f"{k.removeprefix('stats_')} {v}" for k, v in extra.items()))
        if vk_lines:
            lines += ["", "vkpipe's own `stats` (median of 5 extra frames):"] + vk_lines
    if report.get("check"):
        base = "vkpipe-forward" if "vkpipe-forward" in peers else "vkpipe"
        lines += ["", f"Picture check (first frame vs {SHORT_NAMES.get(base, base)}'s; levels of 255; "
                      "interior = away from silhouette edges; exact = mean |picture − exact reference| "
                      "over every pixel, the reference one ray per pixel centre; a vkpipe path that "
                      "shades from the exact surface may differ inside and is ok when it is no farther "
                      "from the exact reference than the forward picture):", "",
                  "| workload | entry | max | mean | interior max | interior mean | pixels > 3 | exact | ok |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for w, per_peer in report["check"].items():
            exact = per_peer.get("_exact", {}).get(base)
            if exact:
                lines.append(f"| {w.upper()} | {base} | | | | | | {exact['mean']:.3f} | |")
            for peer, d in per_peer.items():
                if peer.startswith("_"):
                    continue
                if "error" in d:
                    lines.append(f"| {w.upper()} | {peer} | {d['error']} | | | | | | ✗ |")
                else:
                    e = d.get("exact_error")
                    lines.append(f"| {w.upper()} | {peer} | {d['max']} | {d['mean']:.3f} | {d['interior_max']} "
                                 f"| {d['interior_mean']:.3f} | {100 * d['over_3_fraction']:.3f} % "
                                 f"| {'' if e is None else format(e['mean'], '.3f')} "
                                 f"| {'✓' if d['ok'] else '✗'} |")
    lines += ["", "The machine is noisy (±5–20 %): compare ratios within one run, not across runs.", ""]
    return "\n".join(lines)


def entries_table(report: dict, workloads: list[str], others: list[str]) -> list[str]:
    """Each vkpipe entry (the default path and each forced one) ÷ each other entry, wall
    and CPU, with the targets marked."""
    entries = report["ratios"].get("entries", {})
    if not entries or (list(entries) == ["vkpipe"] and not any(p in PEER_TARGETS for p in others)):
        return []        # the tables above say it all
    lines = ["", "Each vkpipe path ÷ each peer, same run: wall-time ratio of the medians (CPU-time "
                 "ratio in brackets; targets: ≤ 0.9 against moderngl and wgpu; against "
                 "moderngl-const W2 ≤ 0.7 and W3 ≤ 0.8):", "",
             "| vkpipe entry | ÷ peer | " + " | ".join(w.upper() for w in workloads) + " |",
             "|---|---" + "|---" * len(workloads) + "|"]
    for entry, table in entries.items():
        for peer in others:
            cells = []
            for w in workloads:
                r = table.get(w, {}).get(peer)
                if r is None:
                    cells.append("–")
                    continue
                goal = target(peer, w)
                mark = "" if goal is None else (" ✓" if r["wall"] <= goal else " ✗")
                cells.append(f"{r['wall']:.2f}{mark} ({r['cpu']:.2f})")
            lines.append(f"| {SHORT_NAMES.get(entry, entry)} | {SHORT_NAMES.get(peer, peer)} | "
                         + " | ".join(cells) + " |")
    return lines


README_BEGIN = "<!-- latest results: written by benchmarks/run.py --readme -->"
README_END = "<!-- end of latest results -->"


def _replace_between_markers(readme: Path, table: str) -> None:
    body = readme.read_text()
    start, end = body.find(README_BEGIN), body.find(README_END)
    if start < 0 or end < start:
        log(f"{readme}: no results markers, not updated")
        return
    readme.write_text(body[:start + len(README_BEGIN)] + "\n" + table + "\n" + body[end:])
    log(f"updated {readme}")


def _first_tables(text: str, count: int) -> str:
    """The first ``count`` Markdown tables of ``text`` with the line before each."""
    lines, out, tables, previous = text.splitlines(), [], 0, ""
    i = 0
    while i < len(lines) and tables < count:
        if lines[i].startswith("|"):
            out += ["", previous, ""] if previous else [""]
            while i < len(lines) and lines[i].startswith("|"):
                out.append(lines[i])
                i += 1
            tables += 1
        else:
            if lines[i].strip():
                previous = lines[i]
            i += 1
    return "\n".join(out).strip()


def update_readme(text: str) -> None:
    # The run's own title becomes a sub-heading under the README's section.
    _replace_between_markers(HERE / "README.md", text.replace("# vkpipe benchmark — ", "### Run of ", 1).strip())
    # The project README shows the frame table and the ratios of the same run.
    title = text.splitlines()[0].replace("# vkpipe benchmark — ", "")
    summary = f"Latest `make bench` ({title}; details in benchmarks/results/latest.md):\n\n" + _first_tables(text, 2)
    _replace_between_markers(HERE.parent / "README.md", summary)
