#!/usr/bin/env bash
# Runs the whole benchmark suite and writes its tables into BENCHMARKS.md, between the lines
# "<!-- bench:begin -->" and "<!-- bench:end -->" (everything else in the file is left alone).
#
#   scripts/bench.sh [REPEAT]     # REPEAT: timed repetitions per measurement (default 5)
#
# The raw measurements (one JSON object per line, as `irlab bench --json` prints them) are kept
# in target/bench.jsonl. Run it on a quiet machine: nothing else should use the cores.
set -euo pipefail
cd "$(dirname "$0")/.."
repeat="${1:-5}"

cargo build --release --workspace --quiet
raw=target/bench.jsonl
{
    ./target/release/irlab bench --json --workload all --repeat "$repeat"
    ./target/release/irlab bench --json --workload scaling --repeat "$repeat"
} >"$raw"

python3 - "$raw" BENCHMARKS.md "$repeat" <<'EOF'
import json, platform, subprocess, sys, datetime

raw, target, repeat = sys.argv[1], sys.argv[2], sys.argv[3]
rows = [json.loads(line) for line in open(raw) if line.strip()]

def cpu_model():
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"

def cores():
    return subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()

def commit():
    r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return r.stdout.strip() or "unknown"

def spread(m):
    return f"{m['min_seconds']:.4f}–{m['max_seconds']:.4f}"

out = []
out.append(f"Measured {datetime.date.today()} at commit `{commit()}` on {cores()} cores of "
           f"{cpu_model()} (`scripts/bench.sh {repeat}`: medians of {repeat} repetitions, interleaved).")
out.append("")

engines = [m for m in rows if m["workload"] in ("rl", "aff", "irl")]
if engines:
    out.append("### Kernels against the scalar reference (one thread)")
    out.append("")
    out.append("| workload | implementation | env-steps | median s | min–max s | M env-steps/s | cycles/step at 3.4 GHz | × reference |")
    out.append("|---|---|---:|---:|---:|---:|---:|---:|")
    for w in ("rl", "aff", "irl"):
        ms = [m for m in engines if m["workload"] == w]
        ref = next((m for m in ms if m["impl"] == "reference"), None)
        for m in ms:
            ratio = m["msteps_per_s"] / ref["msteps_per_s"] if ref else float("nan")
            out.append(f"| {w} | {m['impl']} | {m['steps']} | {m['seconds']:.4f} | {spread(m)} | "
                       f"{m['msteps_per_s']:.1f} | {3400 / m['msteps_per_s']:.1f} | {ratio:.2f} |")
    out.append("")

sweep = [m for m in rows if m["workload"] == "sweep"]
if sweep:
    pts = sweep[0].get("points", "?")
    out.append(f"### Sweep server ({pts} points of aff, 100 runs × 1000 episodes each)")
    out.append("")
    out.append("| path | median s | min–max s | M env-steps/s | × 1 worker | ÷ (workers × engine alone) | CPU % | coordinator CPU %: all / serving | s outside serving |")
    out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    for m in sweep:
        who = f"{m['workers']} workers" if "workers" in m else "1 thread"
        name = f"{m['impl']}, {who}"
        def cell(key, fmt):
            return fmt.format(m[key]) if key in m else ""
        out.append(f"| {name} | {m['seconds']:.4f} | {spread(m)} | {m['msteps_per_s']:.1f} | "
                   f"{cell('speedup_vs_1_worker', '{:.2f}')} | "
                   f"{cell('vs_engine_rate_times_workers', '{:.2f}')} | "
                   f"{cell('cpu_percent', '{:.0f}')} | "
                   f"{cell('coordinator_cpu_percent', '{:.1f} / ')}{cell('coordinator_cpu_percent_serving', '{:.1f}')} | "
                   f"{cell('seconds_outside_serving', '{:.3f}')} |")
    out.append("")

advice = [m for m in rows if m["workload"] == "advice"]
if advice:
    out.append("### Advice: built-in advisor against attached ones (irl, one apprentice thread)")
    out.append("")
    out.append("| advisor | env-steps | median s | M env-steps/s | questions | questions/s | "
               "latency p50 ms | p99 ms | questions per request | advisor CPU µs per question |")
    out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for m in advice:
        def cell(key, fmt):
            return fmt.format(m[key]) if m.get(key) is not None else ""
        out.append(f"| {m['impl']} | {m['steps']} | {m['seconds']:.4f} | {m['msteps_per_s']:.2f} | "
                   f"{cell('questions', '{}')} | {cell('questions_per_s', '{:.0f}')} | "
                   f"{cell('latency_p50_ms', '{:.3f}')} | {cell('latency_p99_ms', '{:.3f}')} | "
                   f"{cell('questions_per_request', '{:.1f}')} | "
                   f"{cell('advisor_cpu_us_per_question', '{:.3f}')} |")
    out.append("")

connect = [m for m in rows if m["workload"] == "advice-connect"]
if connect:
    out.append("### Advice: connecting an apprentice and an advisor")
    out.append("")
    out.append("| requests in flight | median s | page faults |")
    out.append("|---:|---:|---:|")
    for m in connect:
        out.append(f"| {m['requests_in_flight']} | {m['seconds']:.4f} | {m['page_faults']:.0f} |")
    out.append("")

trips = [m for m in rows if m["workload"] == "advice-round-trip"]
if trips:
    out.append("### Advice: one request there and back, both ends in one thread (no wake-ups)")
    out.append("")
    out.append("| questions per request | µs per request | ns per question |")
    out.append("|---:|---:|---:|")
    for m in trips:
        out.append(f"| {m['questions_per_request']} | {m['us_per_request']:.2f} | "
                   f"{m['ns_per_question']:.1f} |")
    out.append("")

strategies = [m for m in rows if m["workload"] == "strategies"]
if strategies:
    s0 = strategies[0]
    out.append(f"### Teaching strategies ({s0['kernel']} kernel, irl, C = 1, unlimited budget, "
               f"{s0['runs']} runs × {s0['episodes']} episodes, one thread)")
    out.append("")
    out.append("| strategy | env-steps | steps/episode | median s | min–max s | M env-steps/s | cycles/step at 3.4 GHz | × random | steps-only sink: M env-steps/s |")
    out.append("|---|---:|---:|---:|---:|---:|---:|---:|---:|")
    tallied = [m for m in strategies if m.get("sink", "tallies") == "tallies"]
    counted = {m["impl"]: m for m in strategies if m.get("sink") == "steps"}
    random = next((m for m in tallied if m["impl"] == "random"), None)
    for m in tallied:
        ratio = m["msteps_per_s"] / random["msteps_per_s"] if random else float("nan")
        c = counted.get(m["impl"])
        alone = f"{c['msteps_per_s']:.1f}" if c else ""
        out.append(f"| {m['impl']} | {m['steps']} | {m['steps'] / m['episode_records']:.1f} | "
                   f"{m['seconds']:.4f} | {spread(m)} | "
                   f"{m['msteps_per_s']:.1f} | {3400 / m['msteps_per_s']:.1f} | {ratio:.2f} | {alone} |")
    out.append("")

explorations = [m for m in rows if m["workload"] == "explorations"]
if explorations:
    e0 = explorations[0]
    out.append(f"### Exploration rules ({e0['kernel']} kernel, aff, {e0['runs']} runs × {e0['episodes']} episodes, one thread)")
    out.append("")
    out.append("| exploration | env-steps | median s | min–max s | M env-steps/s | cycles/step at 3.4 GHz | time per env-step ÷ egreedy's |")
    out.append("|---|---:|---:|---:|---:|---:|---:|")
    egreedy = next((m for m in explorations if m["impl"] == "egreedy"), None)
    for m in explorations:
        ratio = egreedy["msteps_per_s"] / m["msteps_per_s"] if egreedy else float("nan")
        out.append(f"| {m['impl']} | {m['steps']} | {m['seconds']:.4f} | {spread(m)} | "
                   f"{m['msteps_per_s']:.1f} | {3400 / m['msteps_per_s']:.1f} | {ratio:.2f} |")
    out.append("")

scaling = [m for m in rows if m["workload"] == "scaling"]
if scaling:
    out.append(f"### Scaling (aff, {scaling[0]['impl']} kernel, one thread)")
    out.append("")
    out.append("| runs | episodes | batch | env-steps | median s | M env-steps/s | ns per env-step |")
    out.append("|---:|---:|---:|---:|---:|---:|---:|")
    for m in scaling:
        ns = 1e9 * m["seconds"] / m["steps"]
        out.append(f"| {m['runs']} | {m['episodes']} | {m['batch']} | {m['steps']} | "
                   f"{m['seconds']:.4f} | {m['msteps_per_s']:.1f} | {ns:.2f} |")
    out.append("")

memory = next((m for m in rows if m["workload"] == "memory"), None)
if memory:
    out.append("### Memory per environment")
    out.append("")
    out.append("| Q-table | random stream | other state | total | for 1 M environments |")
    out.append("|---:|---:|---:|---:|---:|")
    out.append(f"| {memory['q_table_bytes']} B | {memory['rng_bytes']} B | {memory['other_bytes']} B | "
               f"{memory['bytes_per_environment']} B | {memory['bytes_for_1m_environments'] / 1e9:.3f} GB |")
    out.append("")

text = open(target).read()
begin, end = "<!-- bench:begin -->", "<!-- bench:end -->"
if begin not in text or end not in text:
    sys.exit(f"{target}: the markers {begin} and {end} are missing")
head, rest = text.split(begin, 1)
_, tail = rest.split(end, 1)
open(target, "w").write(head + begin + "\n" + "\n".join(out) + end + tail)
print(f"{target}: tables written from {raw}")
EOF
