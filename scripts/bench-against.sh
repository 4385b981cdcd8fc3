#!/usr/bin/env bash
# Measures this checkout's kernels side by side with those of another commit: builds COMMIT in
# a temporary worktree, then runs `irlab bench --workload W --repeat 3 --json` of the two
# binaries in turn (the order alternating each round), and prints per workload and kernel the
# median M env-steps/s of each and the median of the rounds' ratios (this checkout ÷ COMMIT).
#
#   scripts/bench-against.sh COMMIT [ROUNDS] [WORKLOAD...]   # default: 6 rounds of aff irl rl
#
# Kernels only one binary has (a kernel added or removed in between) are listed without a
# ratio. Run it on a quiet machine: nothing else should use the cores.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ $# -lt 1 ]; then
    echo "usage: scripts/bench-against.sh COMMIT [ROUNDS] [WORKLOAD...]" >&2
    exit 2
fi
commit="$1"
rounds="${2:-6}"
workloads=("${@:3}")
[ "${#workloads[@]}" -eq 0 ] && workloads=(aff irl rl)
if ! [[ "$rounds" =~ ^[1-9][0-9]*$ ]]; then
    echo "ROUNDS $rounds: must be a whole number of at least 1" >&2
    exit 2
fi
old=$(git rev-parse --short --verify "$commit^{commit}" 2>/dev/null) || {
    echo "COMMIT $commit: not a commit of this repository" >&2
    exit 2
}

tree=$(mktemp -d)
trap 'git worktree remove --force "$tree" >/dev/null 2>&1 || rm -rf "$tree"' EXIT
git worktree add --quiet --detach --force "$tree" "$old"
echo "building $old and this checkout" >&2
cargo build --release --quiet --manifest-path "$tree/Cargo.toml" --target-dir target/against
cargo build --release --quiet
cp target/against/release/irlab "$tree/irlab-$old"

python3 - "$tree/irlab-$old" target/release/irlab "$rounds" "${workloads[@]}" <<'EOF'
import collections, json, statistics, subprocess, sys

old, new, rounds, workloads = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4:]
# rates[workload, impl][binary] = M env-steps/s of each round
rates = collections.defaultdict(lambda: {old: [], new: []})
for w in workloads:
    for r in range(rounds):
        for binary in ([old, new] if r % 2 == 0 else [new, old]):
            run = subprocess.run(
                [binary, "bench", "--workload", w, "--repeat", "3", "--json"],
                capture_output=True, text=True,
            )
            if run.returncode != 0:
                sys.exit(f"{binary} bench --workload {w} failed:\n{run.stderr.strip()}")
            # A workload may measure one kernel twice (the strategies, into two sinks).
            seen = collections.Counter()
            for line in run.stdout.splitlines():
                try:
                    m = json.loads(line)
                except json.JSONDecodeError:
                    continue  # not a measurement
                if isinstance(m, dict) and "impl" in m and "msteps_per_s" in m:
                    imp = m["impl"] + (f" #{seen[m['impl']] + 1}" if seen[m["impl"]] else "")
                    seen[m["impl"]] += 1
                    rates[w, imp][binary].append(m["msteps_per_s"])
print(f"{'workload':<10} {'kernel':<28} {'before':>9} {'now':>9} {'ratio':>7}")
for (w, imp), by in rates.items():
    a, b = by[old], by[new]
    med = lambda v: f"{statistics.median(v):9.1f}" if v else f"{'-':>9}"
    ratio = (f"{statistics.median(y / x for x, y in zip(a, b)):7.3f}"
             if len(a) == len(b) == rounds else f"{'-':>7}")
    print(f"{w:<10} {imp:<28} {med(a)} {med(b)} {ratio}")
EOF
