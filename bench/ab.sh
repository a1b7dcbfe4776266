#!/usr/bin/env bash
# A/B of two builds of the engine on this machine, whose speed wanders by up to a half
# within minutes and whose host steals up to half its CPU time: runs the same command with
# each binary in turn, ROUNDS times, on one rayon thread, and prints the user CPU time of
# each run (steal is not counted in it; one thread spins no idle workers), then the last
# line of the command's output.
#
#   bench/ab.sh OLD_BINARY NEW_BINARY ROUNDS ARGS...
#   bench/ab.sh /tmp/noctiluca-before target/release/noctiluca 3 \
#       bench realtime --solver pbf --pbf-iterations 4 --sim-time 0.5
#
# Keep a copy of the old binary first (cp target/release/noctiluca /tmp/noctiluca-before):
# building the new one overwrites it.
#
#   bench/ab.sh --instructions OLD_BINARY NEW_BINARY ARGS...
#
# counts instead the instructions each build executes (valgrind's callgrind, one rayon
# thread, one run each: about 50 times slower, so keep the run short, e.g. --sim-time 0.2).
# The count does not depend on the machine's phase or its host's steal: an A/B of a change
# a few per cent wide, which user time (up to ±25 % between runs of one binary on some
# days) cannot resolve.
set -euo pipefail
if [ "${1:-}" = "--instructions" ]; then
    shift
    if [ $# -lt 3 ]; then
        sed -n '2,21p' "$0" >&2
        exit 2
    fi
    command -v valgrind > /dev/null || { echo "error: valgrind is not installed (apt-get install valgrind)" >&2; exit 2; }
    old=$1 new=$2
    shift 2
    for b in "$old" "$new"; do
        [ -x "$b" ] || { echo "error: $b is not an executable" >&2; exit 2; }
        log=$(mktemp)
        RAYON_NUM_THREADS=1 valgrind --tool=callgrind --callgrind-out-file=/dev/null "$b" "$@" > "$log" 2>&1 || {
            echo "error: $b $* failed:" >&2
            tail -5 "$log" >&2
            rm -f "$log"
            exit 1
        }
        ir=$(sed -n 's/.*Collected : \([0-9]*\).*/\1/p' "$log")
        printf '%-40s instructions %15s  | %s\n' "$b" "$ir" "$(grep -v '^==' "$log" | tail -1)"
        rm -f "$log"
    done
    exit 0
fi
if [ $# -lt 4 ]; then
    sed -n '2,21p' "$0" >&2
    exit 2
fi
old=$1 new=$2 rounds=$3
shift 3
for b in "$old" "$new"; do
    [ -x "$b" ] || { echo "error: $b is not an executable" >&2; exit 2; }
done
out=$(mktemp)
trap 'rm -f "$out"' EXIT
for r in $(seq "$rounds"); do
    for b in "$old" "$new"; do
        RAYON_NUM_THREADS=1 /usr/bin/env time -f "%U" -o "$out.time" "$b" "$@" > "$out" 2>&1 || {
            echo "error: $b $* failed:" >&2
            tail -5 "$out" >&2
            exit 1
        }
        printf 'round %s  %-40s user %6.2f s  | %s\n' "$r" "$b" "$(cat "$out.time")" "$(tail -1 "$out")"
    done
done
rm -f "$out.time"
