#!/usr/bin/env bash
# Measures the Slurm path on a local single-node cluster against `irlab sweep` on the same
# machine, and `irlab merge` of a sweep of 10 000 points × 1000 episodes; prints the tables of
# BENCHMARKS.md's "Many machines" section (medians of REPEAT runs, the paths interleaved).
#
#   scripts/bench-slurm.sh [REPEAT]     # default 5; starts scripts/slurm-local.sh if needed
set -euo pipefail
cd "$(dirname "$0")/.."
repeat=${1:-5}
cargo build --release --quiet
irlab=$PWD/target/release/irlab
if [[ -z ${SLURM_CONF:-} ]] || ! sinfo -h >/dev/null 2>&1; then
    conf=$(scripts/slurm-local.sh start)
    export "${conf?}"
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT

python3 - "$irlab" "$work" "$repeat" <<'EOF'
import os, statistics, subprocess, sys, time, tomllib

irlab, work, repeat = sys.argv[1], sys.argv[2], int(sys.argv[3])

def sweep_file(name, points, runs):
    alphas = ", ".join(f"{0.05 + 0.9 * i / points:.4f}" for i in range(points))
    path = os.path.join(work, f"{name}.toml")
    with open(path, "w") as f:
        f.write(f'name = "{name}"\nruns = {runs}\nepisodes = 1000\n[params]\nmethod = "aff"\n'
                f'affordances = "oracle"\n[grid]\nalpha = [{alphas}]\n')
    return path

def run(*args):
    subprocess.run([irlab, *args], check=True, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)

def toml(path):
    with open(path, "rb") as f:
        return tomllib.load(f)

def median(xs):
    return statistics.median(xs)

# 1. The Slurm path against irlab sweep: 96 points × 1000 runs × 1000 episodes (≈ 6 s of engine
#    work on one core: the 1-worker sweep, within a few % of the engine alone, measures it), on
#    the machine's two cores.
points = 96
file = sweep_file("slurm", points, 1000)
rows = {}
def add(key, **values):
    for k, v in values.items():
        rows.setdefault(key, {}).setdefault(k, []).append(v)

for rep in range(repeat):
    for workers in (1, 2):
        out = os.path.join(work, f"one-{workers}-{rep}")
        t = time.time()
        run("sweep", file, "--out", out, "--workers", str(workers))
        add(f"irlab sweep, {workers} worker{'s' * (workers > 1)}", total=time.time() - t)
    for tasks in (2, 4):
        out = os.path.join(work, f"slurm-{tasks}-{rep}")
        t = time.time()
        run("slurm", file, "--out", out, "--tasks", str(tasks), "--cpus-per-task", "1")
        submitted = time.time()
        manifest = os.path.join(out, "manifest.toml")
        while not os.path.exists(manifest):
            time.sleep(0.01)
        done = os.path.getmtime(manifest)
        sub = toml(os.path.join(out, "slurm", "submitted.toml"))
        shards = [os.path.join(out, "shards", str(i)) for i in range(tasks)]
        starts = [toml(os.path.join(s, "session.toml"))["started"] for s in shards]
        ends = [st + toml(os.path.join(s, "manifest.toml"))["summary"]["wall_seconds"]
                for st, s in zip(starts, shards)]
        merge_read = toml(os.path.join(out, "execution.toml"))["read_seconds"]
        add(f"irlab slurm, {tasks} tasks × 1 CPU",
            total=done - t,
            submit=submitted - t,
            to_first_task=min(starts) - sub["submitted"],
            shards=max(ends) - min(starts),
            to_merge_end=done - max(ends),
            merge_read=merge_read)
        with open(os.path.join(out, "episodes.csv"), "rb") as a, \
             open(os.path.join(work, f"one-2-{rep}", "episodes.csv"), "rb") as b:
            assert a.read() == b.read(), "the merged episodes.csv differs"

print(f"### The Slurm path against irlab sweep ({points} aff points × 1000 runs × 1000 episodes, medians of {repeat})\n")
print("| path | total s | irlab slurm s | submit → first task s | shards s | last shard → merged s | merge: reading journals s |")
print("|---|---:|---:|---:|---:|---:|---:|")
for key, v in rows.items():
    cell = lambda k: f"{median(v[k]):.3f}" if k in v else ""
    print(f"| {key} | {cell('total')} | {cell('submit')} | {cell('to_first_task')} | "
          f"{cell('shards')} | {cell('to_merge_end')} | {cell('merge_read')} |")
print()

# 2. irlab merge of 10 000 points × 1000 episodes (1 run each), from 4 shards.
file = sweep_file("merge10k", 10000, 1)
out = os.path.join(work, "merge10k")
for i in range(4):
    run("sweep", file, "--out", out, "--shard", f"{i}/4", "--workers", "2")
journal = sum(os.path.getsize(os.path.join(out, "shards", str(i), "journal.bin")) for i in range(4))
times, reads = [], []
for rep in range(repeat):
    t = time.time()
    run("merge", out)
    times.append(time.time() - t)
    reads.append(toml(os.path.join(out, "execution.toml"))["read_seconds"])
size = os.path.getsize(os.path.join(out, "episodes.csv"))
print(f"### irlab merge of 10 000 points × 1000 episodes from 4 shards (medians of {repeat})\n")
print("| journals MB | episodes.csv MB | merge s | of it reading the journals s | writing the files s |")
print("|---:|---:|---:|---:|---:|")
print(f"| {journal / 1e6:.0f} | {size / 1e6:.0f} | {median(times):.2f} | {median(reads):.2f} | "
      f"{median(times) - median(reads):.2f} |")
EOF
