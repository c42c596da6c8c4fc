"""The fuzz campaign of `make fuzz`: N generated cases through the real CLI, counted
by outcome, written to benchmarks/results/fuzz.{md,json}.

    .venv/bin/python tests/fuzz/campaign.py [--cases 10000] [--seed 0] [--timeout 60] [--out DIR]

Cases (tests/fuzz/scenes.py): scene tables drawn from the schema, TOML text
mutated from tests/scenes/ and examples/, command-line options, and scene
paths that are not scene files. Every case runs with the validation layer on
(tests/fuzz/harness.py). The rule: exit 0 with an empty stderr and a valid
PNG, or exit 2 / 3 with one line on stderr; anything else is counted as a bug
and listed in the report with its command line and files.
"""
from __future__ import annotations

import argparse
import datetime
import json
import platform
import sys
import time
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))   # tests/, for the fuzz package

from fuzz.harness import GOOD, OUTCOMES, ROOT, Runner, summary, to_json  # noqa: E402


def campaign(count: int, seed: int, timeout: float, progress: bool = True) -> tuple[Counter, Counter, list]:
    from hypothesis import HealthCheck, Phase, given, settings
    from hypothesis import seed as hypothesis_seed

    from fuzz.scenes import cases

    counts: Counter = Counter()
    labels: Counter = Counter()
    bugs: list = []
    started = time.monotonic()
    with Runner(timeout=timeout) as runner:
        @hypothesis_seed(seed)
        @settings(max_examples=count, database=None, deadline=None, phases=[Phase.generate],
                  suppress_health_check=list(HealthCheck))
        @given(cases())
        def run(case):
            result = runner.run(case)
            counts[result.outcome] += 1
            labels[(case.label.split()[0], result.outcome)] += 1
            if result.outcome not in GOOD:
                bugs.append(result)
                print(result.describe(), file=sys.stderr, flush=True)
            done = sum(counts.values())
            if progress and done % 100 == 0:
                print(f"{done} cases, {time.monotonic() - started:.0f} s: "
                      + ", ".join(f"{k} {v}" for k, v in counts.items()), file=sys.stderr, flush=True)

        run()
    return counts, labels, bugs


def write_report(out: Path, counts: Counter, labels: Counter, bugs: list, seed: int, seconds: float) -> None:
    data = summary(counts)
    data.update({
        "seed": seed, "seconds": round(seconds, 1),
        "date": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "python": platform.python_version(), "validation_layer": True,
        "by_kind": {f"{kind} / {outcome}": n for (kind, outcome), n in sorted(labels.items())},
        "bug_cases": [{"outcome": b.outcome, "code": b.code, "argv": b.case.argv, "label": b.case.label,
                       "stderr": b.stderr[:2000]} for b in bugs[:50]],
    })
    out.mkdir(parents=True, exist_ok=True)
    (out / "fuzz.json").write_text(to_json(data))
    rows = "\n".join(f"| {name} | {counts.get(name, 0)} |" for name in OUTCOMES)
    kinds = "\n".join(f"| {kind} | {outcome} | {n} |" for (kind, outcome), n in sorted(labels.items()))
    listed = "\n".join(f"- {b.outcome}, code {b.code}: `{b.case.argv!r}` ({b.case.label}): "
                       f"`{b.stderr.strip()[:300]!r}`" for b in bugs[:50]) or "none"
    (out / "fuzz.md").write_text(f"""# Fuzz campaign

`make fuzz` ({data['date']}, Python {data['python']}, seed {seed}, {seconds / 60:.1f} min):
{data['cases']} generated command lines through `vkpipe render` (in-process, a worker
process per run of cases, the Khronos validation layer on, 16 x 12 images). The rule:
exit 0 with an empty stderr and a valid PNG, or exit 2 (bad input) / 3 (no device)
with exactly one line on stderr. Everything below the first three rows is a bug.

| outcome | cases |
|---|---|
{rows}

**Bugs: {data['bugs']}.**

By kind of case (`schema`: scene tables drawn from docs/scene-format.md; `mutation`:
TOML text mutated from tests/scenes/ and examples/; `file`: a scene path that is not
a scene file):

| kind | outcome | cases |
|---|---|---|
{kinds}

Bug cases (at most 50):

{listed}
""")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cases", type=int, default=10_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout", type=float, default=60.0, help="seconds per case before it is a hang")
    parser.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    args = parser.parse_args()
    started = time.monotonic()
    counts, labels, bugs = campaign(args.cases, args.seed, args.timeout)
    seconds = time.monotonic() - started
    write_report(Path(args.out), counts, labels, bugs, args.seed, seconds)
    print(json.dumps(summary(counts)))
    return 1 if bugs else 0


if __name__ == "__main__":
    sys.exit(main())
