#!/usr/bin/env bash
# The GPU path measured where it runs, into one JSON file (README "GPU figures"):
#   - `bench realtime` on the GPU backend: wall seconds per simulated second on the first
#     1.0 s of the reference dam break (10,404 particles, and 95,904), each solver with its
#     own adaptive step, DFSPH at 0.1 % and 0.05 % (its iterations per substep, against the
#     CPU's in the README); and DFSPH at 0.1 % again with no iteration reserve and with all
#     100 iterations recorded (`--gpu-iteration-reserve 1,100`; the default records twice
#     the last frames' estimate, those a converged solve leaves over launch nothing), so
#     that what an idle iteration costs on this GPU is read beside the default;
#   - `bench sph` on the GPU backend for every solver at about 100k, 1M and 4M particles
#     (reference dam break), with counts per substep (dispatches, bytes uploaded, blocking
#     waits) and the GPU's own time per substep and per pass from timestamps where the
#     adapter has them inside passes;
#   - the default scene on the GPU (scenes/default_gpu.toml, 100k particles) at 1920x1080
#     with rendering, headless, its `--stats` (frame time per phase, GPU pass times, counts);
#   - the renderer alone at 1920x1080, 100k and 1M particles;
#   - the glow on the GPU, declarative and with a NumPy frame hook, at 100k and 1M;
#   - the stereo ingestion of a 307,200-point frame (640x480).
# Under 8 minutes on a real GPU. On lavapipe (no GPU) only the smoke sizes are meant:
#   bench/gpu.sh --smoke [--bin PATH] [--out FILE]
# Options: --smoke (small sizes, seconds; CI runs it), --bin the noctiluca binary (default:
# a release build, built here), --out the JSON (default bench/gpu-results.json).
set -euo pipefail
cd "$(dirname "$0")/.."
smoke=0
bin=""
out="bench/gpu-results.json"
while [ $# -gt 0 ]; do
  case "$1" in
    --smoke) smoke=1 ;;
    --bin) bin="$2"; shift ;;
    --out) out="$2"; shift ;;
    *) echo "bench/gpu.sh: unknown option $1 (see the comment at the top)" >&2; exit 2 ;;
  esac
  shift
done
if [ -z "$bin" ]; then
  cargo build --release -p noctiluca >&2
  bin=./target/release/noctiluca
fi
export XDG_RUNTIME_DIR="${XDG_RUNTIME_DIR:-$(mktemp -d)}"
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
if [ "$smoke" = 1 ]; then
  # n²(2n+2) particles: 6 → 504, 8 → 1,152.
  sph_n=6,8; sph_steps=4; particles=2000; frames=3; points=3000
  realtime_n="6"; realtime_s=0.1
  # The default scene itself (3,380 particles), switched to the GPU.
  sed 's/^backend = "cpu"/backend = "gpu"/' scenes/default.toml > "$tmp/scene.toml"
  scene_frames=3
else
  # 36 → 95,904; 79 → 998,560; 126 → 4,032,504.
  sph_n=36,79,126; sph_steps=30; particles=100000,1000000; frames=30; points=307200
  realtime_n="17 36"; realtime_s=1
  cp scenes/default_gpu.toml "$tmp/scene.toml"
  scene_frames=300
fi
# At 1920x1080, its pattern found from the copy's folder.
python3 - "$tmp/scene.toml" "$PWD/scenes" <<'PY'
import re, sys
path, scenes = sys.argv[1], sys.argv[2]
text = open(path).read()
text = re.sub(r'(?m)^(pattern|mesh) = "(?!/)', lambda m: f'{m.group(1)} = "{scenes}/', text)
text = re.sub(r'(?ms)^\[output\].*?(?=^\[|\Z)', '', text)
open(path, "w").write(text + "\n[output]\nwidth = 1920\nheight = 1080\n")
PY
"$bin" -q run "$tmp/scene.toml" --headless --realtime --frames "$scene_frames" --out "$tmp/frames" \
  --stats "$tmp/scene.json" >&2
realtime=()
for n in $realtime_n; do
  "$bin" -q bench realtime --backend gpu --solver wcsph,dfsph,pbf --tolerance 0.001,0.0005 \
    --n "$n" --sim-time "$realtime_s" --json "$tmp/realtime_$n.json" >&2
  realtime+=("$tmp/realtime_$n.json")
  "$bin" -q bench realtime --backend gpu --solver dfsph --gpu-iteration-reserve 1,100 \
    --n "$n" --sim-time "$realtime_s" --json "$tmp/reserve_$n.json" >&2
  realtime+=("$tmp/reserve_$n.json")
done
"$bin" -q bench sph --backend gpu --solver mueller2003,wcsph,dfsph,pbf --n "$sph_n" \
  --steps "$sph_steps" --warmup 2 --json "$tmp/sph.json" >&2
"$bin" -q bench render --particles "$particles" --width 1920 --height 1080 \
  --frames "$frames" --json "$tmp/render.json" >&2
"$bin" -q bench glow --backend gpu --particles "$particles" --frames "$frames" \
  --json "$tmp/glow.json" >&2
"$bin" -q bench stereo --points "$points" --frames "$frames" --json "$tmp/stereo.json" >&2
python3 - "$tmp" "$out" "$smoke" "${realtime[@]}" <<'PY'
import json, os, platform, sys, datetime
tmp, out, smoke = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
parts = {k: json.load(open(os.path.join(tmp, f"{k}.json"))) for k in ("sph", "scene", "render", "glow", "stereo")}
runs = [(os.path.basename(f), json.load(open(f))) for f in sys.argv[4:]]
parts["realtime"] = [r for f, r in runs if f.startswith("realtime_")]
parts["iteration_reserve"] = [r for f, r in runs if f.startswith("reserve_")]
result = {
    "benchmark": "gpu",
    "smoke": smoke,
    "date": datetime.date.today().isoformat(),
    "host": platform.node(),
    "gpu_adapter": parts["sph"].get("gpu_adapter"),
    "gpu_device_type": parts["sph"].get("gpu_device_type"),
    **parts,
}
os.makedirs(os.path.dirname(os.path.abspath(out)), exist_ok=True)
json.dump(result, open(out, "w"), indent=1)
print(f"bench/gpu.sh: wrote {out} ({result['gpu_adapter']}, {result['gpu_device_type']})")
def num(x, fmt, scale=1.0):
    return "—" if x is None else format(x * scale, fmt)
for run in parts["realtime"] + parts["iteration_reserve"]:
    for r in run["rows"]:
        tol = num(r.get("density_tolerance"), "g", 100)
        reserve = r.get("gpu_iteration_reserve")
        reserve = "" if reserve is None else f" reserve ×{reserve}"
        print(f"  realtime {r['solver']:<6} tol {tol:<5}{reserve} {r['particles']:>9} particles: "
              f"{num(r['wall_s_per_sim_s'], '.3f')} wall s per simulated s "
              f"(GPU {num(r.get('gpu_s_per_sim_s'), '.3f')}), {r['substeps']} substeps, "
              f"{num(r.get('iterations_per_substep'), '.1f')} it/substep, error "
              f"{num(r.get('density_error_mean'), '.2f', 100)}/{num(r.get('density_error_max'), '.2f', 100)} %")
for r in parts["sph"]["rows"]:
    g = r.get("gpu") or {}
    gpu_ms = g.get("gpu_ms_per_substep")
    print(f"  sph {r['solver']:<11} {r['particles']:>9} particles: {r['particle_steps_per_s']:.3e} particle-steps/s, "
          f"{g.get('dispatches_per_substep', 0):.1f} dispatches/substep, "
          f"GPU {gpu_ms:.3f} ms/substep" if gpu_ms else
          f"  sph {r['solver']:<11} {r['particles']:>9} particles: {r['particle_steps_per_s']:.3e} particle-steps/s, "
          f"{g.get('dispatches_per_substep', 0):.1f} dispatches/substep")
PY
