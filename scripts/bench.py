#!/usr/bin/python3
"""The speed guard's runner (docs/performance.md "The speed guard").

Runs the benchmarks that have targets, each against a baseline measured in
the same run, and writes one JSON report of the ratios:

  decode/memcpy    bench_fringe   BM_DecodeUnwrap / BM_MemcpyFrames (48 frames 1920 x 1200)
  process/pass     bench_process  BM_ProcessWarmCache / BM_BaselinePassOverDecodedMaps
  fetch/memcpy     bench_api      BM_FetchMap/0 (Unix socket) / BM_MemcpyMap (a 601 x 601 map)

    scripts/bench.py [--build DIR] [--short] [--out REPORT.json]
                     [--check tests/bench/ratios.json] [--markdown docs/performance.md]

--short     shortened minimum times (PMD_BENCH_MIN_TIME): the CTest guard's run
--check     fails (exit 1) when a ratio exceeds its limit in the file (twice
            its documented value) in three runs of it: a real regression
            fails, noise does not
--markdown  rewrites the report's table in that file, between the markers
            "<!-- bench:begin -->" and "<!-- bench:end -->"

Each benchmark runs on one core (the last one, taskset) so that the ratio
is the single-core figure the targets are written for.
"""
import argparse
import datetime
import json
import os
import subprocess
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# name: (binary under tests/bench, filter, measured prefix, baseline prefix, what)
RATIOS = {
    "decode/memcpy": ("fringe/bench_fringe", "^BM_(MemcpyFrames|DecodeUnwrap)/", "BM_DecodeUnwrap/", "BM_MemcpyFrames/",
                      "decode + unwrap + mask + uncertainty of 48 frames 1920 x 1200, against a memcpy of them"),
    "process/pass": ("pipeline/bench_process", "^BM_(BaselinePassOverDecodedMaps|ProcessWarmCache/)", "BM_ProcessWarmCache/",
                     "BM_BaselinePassOverDecodedMaps", "4 RC rounds, curvature, shape and stress of a 300 mm wafer at 0.5 mm, "
                     "warm cache, against one pass over the decoded maps"),
    "fetch/memcpy": ("api/bench_api", "^BM_(MemcpyMap|FetchMap/0)", "BM_FetchMap/0", "BM_MemcpyMap",
                     "FetchMap of a 601 x 601 map over the Unix socket, against a memcpy of it"),
}


def processor():
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return "unknown"


def last_core():
    try:
        return max(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return 0


def run_benchmark(binary, bench_filter, short):
    env = dict(os.environ)
    if short:
        env["PMD_BENCH_MIN_TIME"] = "0.3"
    # Repetitions, of which the fastest counts (real_ms): on a shared
    # machine noise only ever adds time, to the baseline and the measured
    # alike, and the minimum of a few runs is the figure that repeats.
    cmd = ["taskset", "-c", str(last_core()), binary, "--benchmark_filter=" + bench_filter, "--benchmark_format=json",
           "--benchmark_repetitions=" + ("5" if short else "7"), "--benchmark_enable_random_interleaving=true"]
    p = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, timeout=900)
    if p.returncode != 0:
        raise RuntimeError(f"{binary} exited with {p.returncode}: {p.stderr[-1500:]}")
    return json.loads(p.stdout)


def real_ms(report, prefix):
    """The fastest repetition's real time (ms) of the one benchmark whose
    name starts with prefix."""
    hits = [b for b in report["benchmarks"] if b["name"].startswith(prefix) and b.get("run_type", "iteration") == "iteration"]
    names = {b.get("run_name", b["name"]) for b in hits}
    if len(names) != 1:
        raise RuntimeError(f"{len(names)} benchmarks start with {prefix!r}: {[b['name'] for b in report['benchmarks']]}")
    for b in hits:
        if b.get("error_occurred"):
            raise RuntimeError(f"{b['name']}: {b.get('error_message')}")
    scale = {"ns": 1e-6, "us": 1e-3, "ms": 1.0, "s": 1e3}
    return min(b["real_time"] * scale[b.get("time_unit", "ns")] for b in hits)


def measure_one(build, name, short):
    binary, bench_filter, measured, baseline, what = RATIOS[name]
    report = run_benchmark(os.path.join(build, "tests", "bench", binary), bench_filter, short)
    m, b = real_ms(report, measured), real_ms(report, baseline)
    print(f"{name:14s} {m / b:9.2f}   ({m:.3f} ms / {b:.4f} ms)", flush=True)
    return {"ratio": m / b, "measured_ms": m, "baseline_ms": b, "what": what}


def measure(build, short):
    out = {"processor": processor(), "cores": os.cpu_count(), "date": datetime.date.today().isoformat(),
           "short": short, "ratios": {}}
    for name in RATIOS:
        out["ratios"][name] = measure_one(build, name, short)
    return out


def check(report, limits_file, build):
    """Each ratio against twice its documented value. One past it is
    measured again, twice, and the best of the three counts: a regression
    repeats, a neighbour's burst on a shared machine does not."""
    with open(limits_file) as f:
        limits = json.load(f)["ratios"]
    failed = []
    for name, r in report["ratios"].items():
        if name not in limits:
            failed.append(f"{name}: no documented value in {limits_file}")
            continue
        documented = limits[name]["documented"]
        limit = 2.0 * documented
        for _ in range(2):
            if r["ratio"] <= limit:
                break
            print(f"again     {name}: {r['ratio']:.2f} is past {limit:.2f}", flush=True)
            again = measure_one(build, name, report["short"])
            if again["ratio"] < r["ratio"]:
                r.update(again)
        r["documented"], r["limit"] = documented, limit
        verdict = "ok" if r["ratio"] <= limit else "REGRESSED"
        print(f"{verdict:9s} {name:14s} {r['ratio']:9.2f}  documented {documented:.2f}, limit {limit:.2f}")
        if r["ratio"] > limit:
            failed.append(f"{name}: {r['ratio']:.2f} is past twice its documented {documented:.2f}")
    for name in limits:
        if name not in report["ratios"]:
            failed.append(f"{name}: documented but not measured")
    return failed


def markdown_table(report):
    lines = [f"Processor: {report['processor']} ({report['cores']} cores), measured {report['date']}"
             f"{' (short run)' if report['short'] else ''}, one core (taskset).", "",
             "| ratio | value | measured | baseline | what |", "|---|---|---|---|---|"]
    for name, r in report["ratios"].items():
        lines.append(f"| {name} | {r['ratio']:.2f} | {r['measured_ms']:.3f} ms | {r['baseline_ms']:.4f} ms | {r['what']} |")
    return "\n".join(lines)


def write_markdown(report, path):
    with open(path) as f:
        text = f.read()
    begin, end = "<!-- bench:begin -->", "<!-- bench:end -->"
    if begin not in text or end not in text:
        raise RuntimeError(f"{path} has no {begin} ... {end} section")
    head, rest = text.split(begin, 1)
    _, tail = rest.split(end, 1)
    with open(path, "w") as f:
        f.write(head + begin + "\n" + markdown_table(report) + "\n" + end + tail)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--build", default=os.path.join(REPO, "build", "default"))
    ap.add_argument("--short", action="store_true")
    ap.add_argument("--out")
    ap.add_argument("--check")
    ap.add_argument("--markdown")
    a = ap.parse_args()
    try:
        report = measure(a.build, a.short)
    except (RuntimeError, subprocess.TimeoutExpired, json.JSONDecodeError) as e:
        print(f"bench: {e}", file=sys.stderr)
        return 1
    failed = check(report, a.check, a.build) if a.check else []
    if a.out:
        with open(a.out, "w") as f:
            json.dump(report, f, indent=1)
            f.write("\n")
    if a.markdown:
        write_markdown(report, a.markdown)
    for f in failed:
        print("bench: " + f, file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
