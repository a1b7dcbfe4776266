#!/usr/bin/env bash
# Noctiluca's CPU backend and the peers (salva3d, SPlisHSPlasH) on the same reference dam
# break, the same fixed dt, one after the other in one run; prints particle-steps per second
# and the ratios. Run on an otherwise idle machine. Usage: bench/sph_vs_peers.sh [N] (17).
set -euo pipefail
cd "$(dirname "$0")/.."
n="${1:-17}"
dt=$(python3 -c "print(0.0005 * 19 / ($n + 2))")
out=$(mktemp -d)
cargo build --release -p noctiluca >/dev/null 2>&1
./target/release/noctiluca -q bench sph --n "$n" --backend cpu --solver wcsph,dfsph \
  --dt "$dt" --steps 100 --warmup 20 --json "$out/ours.json" >&2
RESULTS="$out/peers.jsonl" bash bench/peers/run_peers.sh "$n" >/dev/null
python3 - "$out/ours.json" "$out/peers.jsonl" <<'PY'
import json, sys
ours = json.load(open(sys.argv[1]))["rows"]
peers = [json.loads(l) for l in open(sys.argv[2]) if l.strip()]
rows = [(f"noctiluca cpu {r['solver']}", 2, r["particle_steps_per_s"]) for r in ours]
rows += [(f"{p['peer']} {p['solver']}" + (" (2 wall layers)" if p.get("boundary_layers") == 2 else ""),
          p.get("threads"), p["particle_steps_per_s"]) for p in peers]
best = {r[0]: r for r in rows}
print(f"{'solver':<40} {'threads':>7} {'particle-steps/s':>17} {'vs noctiluca dfsph':>19}")
ref = next(r[2] for r in rows if r[0] == "noctiluca cpu dfsph")
for name, th, ps in rows:
    print(f"{name:<40} {th!s:>7} {ps:>17.3e} {ps / ref:>18.2f}x")
PY
