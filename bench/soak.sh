#!/usr/bin/env bash
# The accelerated soak (bench/soak.py): hours of simulated time at full speed, the capture
# killed and restarted, the pattern edited, broken and fixed, an unreachable OSC target;
# resident memory, file descriptors, shared memory and frame times over time.
# Usage: bench/soak.sh [--minutes 60] [--report soak.json] [...]   (exit 1 on a leak or a crash)
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release -p noctiluca -p noctiluca-stereo >&2
exec python3 bench/soak.py --engine target/release/noctiluca "$@"
