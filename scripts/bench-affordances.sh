#!/usr/bin/env bash
# Trains the affordance network in both encodings from seeds 1-10 and writes the table of how
# each training went into BENCHMARKS.md, between the lines "<!-- affordances:begin -->" and
# "<!-- affordances:end -->" (everything else in the file is left alone).
#
#   scripts/bench-affordances.sh [REPEAT] [SEEDS]    # defaults: 3 repetitions, seeds "1 2 … 10"
#   scripts/bench-affordances.sh --table             # rewrite the table from the last raw lines
#
# Every training is `irlab train-affordances --data DATA --encoding E --seed S --out MODEL` with
# the encoding's default settings, on the default data set (collected once). Repetitions are
# interleaved (seed by seed, binary then scaled), so a busy machine slows both alike; iterations
# and restarts are the same in every repetition, the seconds are their median. The raw lines
# (one JSON object per training) are kept in target/bench-affordances.jsonl.
set -euo pipefail
cd "$(dirname "$0")/.."
raw=target/bench-affordances.jsonl
if [ "${1:-}" = "--table" ]; then
    work="" repeat=0 seeds=""
else
    repeat="${1:-3}"
    seeds="${2:-1 2 3 4 5 6 7 8 9 10}"
    cargo build --release --quiet
    work=$(mktemp -d)
    trap 'rm -rf "$work"' EXIT
    ./target/release/irlab collect-affordances --out "$work/data.bin" >/dev/null 2>&1
fi

python3 - "$work" "$repeat" "$seeds" "$raw" BENCHMARKS.md <<'EOF'
import json, re, statistics, subprocess, sys, time, datetime, platform

work, repeat, seeds, raw, target = sys.argv[1], int(sys.argv[2]), sys.argv[3].split(), sys.argv[4], sys.argv[5]
encodings = ["binary", "scaled"]

def commit():
    r = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return r.stdout.strip() or "unknown"

def train(encoding, seed):
    cmd = ["./target/release/irlab", "train-affordances", "--data", f"{work}/data.bin",
           "--encoding", encoding, "--seed", seed, "--out", f"{work}/model.bin", "--force"]
    start = time.monotonic()
    out = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.monotonic() - start
    row = {"encoding": encoding, "seed": int(seed), "seconds": seconds, "fits": out.returncode == 0,
           "commit": commit(), "date": str(datetime.date.today())}
    if out.returncode == 0:
        attempts = re.findall(r"^\s+(\d+)\s+(\d+)\s+(\d+)\s+(solved|iteration limit reached|damping exceeded its maximum)\s+(\d+)\s+([\d.]+)$",
                              out.stdout, re.M)
        row["attempt_log"] = [{"seed": int(a[1]), "iterations": int(a[2]), "stop": a[3], "wrong_pairs": int(a[4])}
                              for a in attempts]
        row["attempts"] = len(attempts)
        row["restarts"] = len(attempts) - 1
        row["iterations"] = int(attempts[-1][2])
        row["total_iterations"] = sum(int(a[2]) for a in attempts)
        row["training_seconds"] = float(re.search(r"iterations, ([\d.]+) s$", out.stdout, re.M).group(1))
    else:
        row["error"] = out.stderr.strip()
        m = re.search(r"in (\d+) attempts?", out.stderr)
        row["attempts"] = int(m.group(1)) if m else None
    return row

def measure():
    rows = []
    with open(raw, "w") as log:
        for rep in range(repeat):
            for seed in seeds:
                for encoding in encodings:
                    row = train(encoding, seed)
                    row["repetition"] = rep + 1
                    rows.append(row)
                    log.write(json.dumps(row) + "\n")
                    log.flush()
                    print(f"rep {rep + 1} seed {seed} {encoding}: {'fits' if row['fits'] else 'does not fit'}, "
                          f"{row.get('attempts')} attempt(s), {row.get('iterations', '-')} iterations, "
                          f"{row['seconds']:.2f} s", file=sys.stderr)
    return rows

if repeat == 0:  # --table: the raw lines of the last measurement
    rows = [json.loads(line) for line in open(raw) if line.strip()]
    repeat = max(r["repetition"] for r in rows)
    seeds = sorted({str(r["seed"]) for r in rows}, key=int)
else:
    rows = measure()

def cpu_model():
    for line in open("/proc/cpuinfo"):
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"

cores = subprocess.run(["nproc"], capture_output=True, text=True).stdout.strip()
out = [f"Measured {rows[0].get('date', datetime.date.today())} at commit `{rows[0].get('commit', commit())}` on "
       f"{cores} cores of {cpu_model()}, a VM shared with other work (`scripts/bench-affordances.sh {repeat}`: "
       f"seconds are medians of {repeat} interleaved repetitions, min–max beside them; iterations and "
       f"restarts are the same in every repetition; ms per iteration = median s / all iterations).",
       "",
       "| seed | encoding | fits exactly | restarts | LM iterations (kept attempt) | LM iterations (all attempts) | median s | min–max s | ms per iteration |",
       "|---:|---|---|---:|---:|---:|---:|---:|---:|"]
summary = {e: [] for e in encodings}
for seed in seeds:
    for encoding in encodings:
        mine = [r for r in rows if r["encoding"] == encoding and str(r["seed"]) == seed]
        first = mine[0]
        secs = [r["seconds"] for r in mine]
        med = statistics.median(secs)
        summary[encoding].append((first, med))
        if first["fits"]:
            out.append(f"| {seed} | {encoding} | yes | {first['restarts']} | {first['iterations']} | "
                       f"{first['total_iterations']} | {med:.2f} | {min(secs):.2f}–{max(secs):.2f} | "
                       f"{1000 * med / first['total_iterations']:.1f} |")
        else:
            out.append(f"| {seed} | {encoding} | no ({first.get('attempts')} attempts) | | | | {med:.2f} | "
                       f"{min(secs):.2f}–{max(secs):.2f} | |")
out.append("")
out.append("| encoding | fit exactly | first attempt fits | restarts: total (most for one seed) | pairs wrong at the end of each failed attempt | median LM iterations (kept attempt) | median s per training | total s (medians) |")
out.append("|---|---:|---:|---:|---|---:|---:|---:|")
for encoding in encodings:
    done = [(r, s) for r, s in summary[encoding] if r["fits"]]
    restarts = [r["restarts"] for r, _ in done]
    iterations = [r["iterations"] for r, _ in done]
    secs = [s for _, s in summary[encoding]]
    n = len(summary[encoding])
    wrong = sorted(a["wrong_pairs"] for r, _ in summary[encoding] for a in r.get("attempt_log", [])
                   if a["stop"] != "solved")
    out.append(f"| {encoding} | {len(done)} of {n} | {restarts.count(0)} of {n} | "
               f"{sum(restarts)} ({max(restarts) if restarts else 0}) | "
               f"{', '.join(map(str, wrong)) or 'none failed'} | "
               f"{statistics.median(iterations) if iterations else '-'} | "
               f"{statistics.median(secs):.2f} | {sum(secs):.1f} |")
out.append("")

text = open(target).read()
begin, end = "<!-- affordances:begin -->", "<!-- affordances:end -->"
if begin not in text or end not in text:
    sys.exit(f"{target}: the markers {begin} and {end} are missing")
head, rest = text.split(begin, 1)
_, tail = rest.split(end, 1)
open(target, "w").write(head + begin + "\n" + "\n".join(out) + end + tail)
print(f"{target}: affordance table written from {raw}")
EOF
