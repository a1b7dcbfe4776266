#!/usr/bin/env bash
# Runs the peer benchmarks on the reference dam break and appends their JSON lines to
# bench/peers/results.jsonl (one line per run). Usage: bench/peers/run_peers.sh [N ...]
# (default: 17). Run it on an otherwise idle machine: both peers use both cores.
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
out="${RESULTS:-$here/results.jsonl}"
steps="${STEPS:-100}"
ns=("$@"); [ ${#ns[@]} -eq 0 ] && ns=(17)

(cd "$here/salva" && cargo build --release)
salva="$here/salva/target/release/salva-peer-bench"
python3 -c 'import importlib.metadata as m; m.version("pysplishsplash")' 2>/dev/null \
  || { echo "pysplishsplash missing: pip install pysplishsplash==2.19.0" >&2; exit 1; }

run() { echo "+ $* (loadavg: $(cut -d" " -f1-3 /proc/loadavg))" >&2; "$@" | tail -n 1 | tee -a "$out"; }
for n in "${ns[@]}"; do
  run "$salva" --n "$n" --steps "$steps" --solver dfsph --threads 2
  run "$salva" --n "$n" --steps "$steps" --solver dfsph --threads 1
  run "$salva" --n "$n" --steps "$steps" --solver iisph --threads 2
  run "$salva" --n "$n" --steps "$steps" --solver dfsph --threads 2 --boundary-layers 2
  run python3 "$here/splishsplash_bench.py" --n "$n" --steps "$steps" --solver dfsph --threads 2
  run python3 "$here/splishsplash_bench.py" --n "$n" --steps "$steps" --solver dfsph --threads 1
  # WCSPH (stiffness 50000, exponent 7) is not stable at the shared default dt: run it at 0.1 ms
  run python3 "$here/splishsplash_bench.py" --n "$n" --steps "$steps" --solver wcsph --threads 2 --dt 0.0001
done
