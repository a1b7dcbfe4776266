#!/usr/bin/env python3
"""An accelerated soak of the installation: what weeks in a gallery do to it, in hours.

The engine runs a camera scene headless at full speed (lockstep: simulated time runs as fast
as the CPU allows, hours of it in an hour or two), while this driver
  - kills the synthetic capture process with SIGKILL and restarts it every --capture-every s,
  - edits the glow pattern, then breaks it (a syntax error), then fixes it, every
    --pattern-every s (the engine reloads it each time and must keep the last good one),
  - sends the sound to an unreachable OSC target (TEST-NET-1, 192.0.2.1) the whole time,
and samples every --sample-every s: the engine's resident memory and open file descriptors,
the shared-memory files of the soak's iceoryx2 domain, and its health report (frame rate,
errors, frame-time percentiles of the last second). It prints a table over time and a
summary, writes everything as JSON (--report), and exits 1 if the engine died or leaked:
resident memory growing faster than --max-rss-kb-per-min after the warm-up, file
descriptors or shared-memory files growing.

Usage: bench/soak.sh [--minutes 60] [...]  (bench/soak.py --help for all options)
"""
import argparse
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DOMAIN = "noctiluca-soak"
SERVICE = "noctiluca/soak/points"

SCENE = """\
name = "soak"
effects = ["water", "stereo", "glow", "sound", "render"]

[tank]
min = [0.0, 0.0, 0.0]
max = [1.2, 0.8, 0.4]

[output]
width = 96
height = 64

[water]
backend = "cpu"
solver = "pbf"
spacing = 0.04

[[water.block]]
min = [0.0, 0.0, 0.0]
max = [1.2, 0.25, 0.4]

[stereo]
service = "{service}"
domain = "{domain}"
fade = 0.5

[glow]
pattern = "pattern.py"

[sound]
targets = ["192.0.2.1:57120"]
rate = 30
"""

PATTERN = '''\
"""The soak's pattern: a per-touch hook and a per-frame hook, edited as the soak runs."""
import numpy as np

import noctiluca as nl

pattern = nl.Pattern("soak", threshold=0.02, decay=DECAY, brightness=1.5, colour="#2060ff")
_touches: list[float] = []


@pattern.on_touch
def burst(touch: nl.Touch) -> None:
    _touches.append(touch.time)


@pattern.on_frame
def paint(frame: nl.Frame) -> None:
    _touches[:] = [t for t in _touches if frame.time - t < 0.5]
    light = frame.light[:, None]
    frame.color = (np.array([0.1, 0.4, 1.0], dtype=np.float32) * light).astype(np.float32)
'''


def rss_kb(pid):
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def fds(pid):
    return len(os.listdir(f"/proc/{pid}/fd"))


def shm(domain):
    """(files, bytes) of iceoryx2 `domain` in /dev/shm."""
    n = b = 0
    prefix = f"iox2_{domain}_"
    for e in os.scandir("/dev/shm"):
        if e.name.startswith(prefix):
            n += 1
            try:
                b += e.stat().st_size
            except OSError:
                pass
    return n, b


def slope(xs, ys):
    """Least-squares slope of ys over xs."""
    if len(xs) < 2:
        return 0.0
    mx, my = sum(xs) / len(xs), sum(ys) / len(ys)
    sxx = sum((x - mx) ** 2 for x in xs)
    return sum((x - mx) * (y - my) for x, y in zip(xs, ys)) / sxx if sxx else 0.0


def percentile(v, q):
    v = sorted(v)
    return v[round((len(v) - 1) * q)] if v else 0.0


def main():
    here = Path(__file__).resolve().parent.parent
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--minutes", type=float, default=60.0, help="wall minutes (default 60)")
    ap.add_argument("--engine", default=str(here / "target/release/noctiluca"))
    ap.add_argument("--capture", default=None,
                    help="noctiluca-capture (default: beside the engine)")
    ap.add_argument("--capture-every", type=float, default=180.0,
                    help="kill -9 and restart the capture this often (s)")
    ap.add_argument("--pattern-every", type=float, default=60.0,
                    help="edit, break, fix the pattern, one step this often (s)")
    ap.add_argument("--sample-every", type=float, default=10.0, help="s between samples")
    ap.add_argument("--warmup", type=float, default=0.25,
                    help="fraction of the run before memory growth is measured")
    ap.add_argument("--max-rss-kb-per-min", type=float, default=256.0,
                    help="resident memory growth after the warm-up that fails the soak")
    ap.add_argument("--report", default=None, help="write the samples and summary as JSON")
    ap.add_argument("--keep", action="store_true", help="keep the work folder (scene, log)")
    a = ap.parse_args()
    capture_bin = a.capture or str(Path(a.engine).with_name("noctiluca-capture"))
    for exe in (a.engine, capture_bin):
        if not os.access(exe, os.X_OK):
            sys.exit(f"soak: {exe} is not built (bench/soak.sh builds both in release)")

    work = Path(tempfile.mkdtemp(prefix="noctiluca-soak-"))
    frames = work / "frames"
    (work / "scene.toml").write_text(SCENE.format(service=SERVICE, domain=DOMAIN))
    decay = [0.25]
    good = lambda: PATTERN.replace("DECAY", f"{decay[0]:.3f}")
    (work / "pattern.py").write_text(good())
    health = work / "health.json"
    env = dict(os.environ, RUST_LOG="warn")
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    log = open(work / "engine.log", "w")

    def start_capture():
        return subprocess.Popen(
            [capture_bin, "synthetic", "--service", SERVICE, "--domain", DOMAIN,
             "--points", "2000"],
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    capture = start_capture()
    engine = subprocess.Popen(
        [a.engine, "run", str(work / "scene.toml"), "--headless", "--out", str(frames),
         "--health", str(health)],
        stdout=log, stderr=subprocess.STDOUT, env=env)
    t0 = time.monotonic()
    end = t0 + a.minutes * 60
    next_capture = t0 + a.capture_every
    next_pattern = t0 + a.pattern_every
    next_sample = t0
    pattern_step = 0
    events = {"capture_restarts": 0, "pattern_edits": 0, "pattern_breaks": 0,
              "pattern_fixes": 0}
    samples = []
    print(f"soak: {a.minutes:g} min in {work}; engine pid {engine.pid}", flush=True)
    print(f"{'min':>6} {'sim s':>8} {'frames':>8} {'fps':>6} {'RSS MB':>8} {'fds':>4} "
          f"{'shm':>4} {'shm MB':>7} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} {'errors':>6}",
          flush=True)
    died = None
    try:
        while time.monotonic() < end:
            now = time.monotonic()
            if engine.poll() is not None:
                died = engine.returncode
                break
            if now >= next_capture:
                capture.send_signal(signal.SIGKILL)
                capture.wait()
                capture = start_capture()
                events["capture_restarts"] += 1
                next_capture += a.capture_every
            if now >= next_pattern:
                step = pattern_step % 3
                if step == 0:
                    decay[0] = 0.2 + 0.1 * ((pattern_step // 3) % 3)
                    (work / "pattern.py").write_text(good())
                    events["pattern_edits"] += 1
                elif step == 1:
                    (work / "pattern.py").write_text(good() + "\nthis is not python (\n")
                    events["pattern_breaks"] += 1
                else:
                    (work / "pattern.py").write_text(good())
                    events["pattern_fixes"] += 1
                pattern_step += 1
                next_pattern += a.pattern_every
            if now >= next_sample:
                try:
                    h = json.loads(health.read_text())
                except (OSError, ValueError):
                    h = {}
                files, nbytes = shm(DOMAIN)
                s = {
                    "t_s": now - t0,
                    "rss_kb": rss_kb(engine.pid),
                    "fds": fds(engine.pid),
                    "shm_files": files,
                    "shm_bytes": nbytes,
                    "sim_time": h.get("sim_time", 0.0),
                    "frame": h.get("frame", 0),
                    "fps": h.get("fps", 0.0),
                    "errors": h.get("errors", 0),
                    "camera": h.get("camera"),
                    "frame_ms_p50": h.get("frame_ms_p50", 0.0),
                    "frame_ms_p99": h.get("frame_ms_p99", 0.0),
                    "frame_ms_max": h.get("frame_ms_max", 0.0),
                }
                samples.append(s)
                print(f"{s['t_s'] / 60:6.1f} {s['sim_time']:8.0f} {s['frame']:8d} {s['fps']:6.1f} "
                      f"{s['rss_kb'] / 1024:8.1f} {s['fds']:4d} {files:4d} {nbytes / 1048576:7.1f} "
                      f"{s['frame_ms_p50']:7.2f} {s['frame_ms_p99']:7.2f} {s['frame_ms_max']:7.2f} "
                      f"{s['errors']:6d}", flush=True)
                # Frames are written to check the renderer runs; the soak keeps no images.
                for f in frames.glob("*.png"):
                    f.unlink(missing_ok=True)
                next_sample += a.sample_every
            time.sleep(0.1)
    finally:
        alive = engine.poll() is None
        if alive:
            engine.send_signal(signal.SIGTERM)
            try:
                engine.wait(timeout=30)
            except subprocess.TimeoutExpired:
                engine.kill()
        capture.kill()
        capture.wait()
        log.close()
        # The capture killed last leaves its node and segments (tens of MB) in the soak's
        # private domain; nothing here starts again to remove them.
        for f in Path("/dev/shm").glob(f"iox2_{DOMAIN}_*"):
            f.unlink(missing_ok=True)

    warm = [s for s in samples if s["t_s"] >= a.warmup * a.minutes * 60]
    growth = slope([s["t_s"] / 60 for s in warm], [s["rss_kb"] for s in warm])
    summary = {
        "minutes": (samples[-1]["t_s"] / 60) if samples else 0.0,
        "sim_seconds": samples[-1]["sim_time"] if samples else 0.0,
        "engine_died": died,
        "events": events,
        "rss_kb_first_warm": warm[0]["rss_kb"] if warm else 0,
        "rss_kb_last": samples[-1]["rss_kb"] if samples else 0,
        "rss_kb_per_min": growth,
        "fds_min": min((s["fds"] for s in warm), default=0),
        "fds_max": max((s["fds"] for s in warm), default=0),
        "shm_files_max": max((s["shm_files"] for s in samples), default=0),
        "shm_files_warm_first": warm[0]["shm_files"] if warm else 0,
        "shm_files_last": samples[-1]["shm_files"] if samples else 0,
        "frame_ms_p50": percentile([s["frame_ms_p50"] for s in samples if s["frame"]], 0.5),
        "frame_ms_p99": percentile([s["frame_ms_p99"] for s in samples if s["frame"]], 0.99),
        "frame_ms_max": max((s["frame_ms_max"] for s in samples), default=0.0),
        "errors": samples[-1]["errors"] if samples else 0,
        "exit_code": engine.returncode,
    }
    problems = []
    if died is not None:
        problems.append(f"the engine exited with {died} during the soak (log: {work}/engine.log)")
    if growth > a.max_rss_kb_per_min:
        problems.append(f"resident memory grows {growth:.0f} KB/min after the warm-up "
                        f"(at most {a.max_rss_kb_per_min:g})")
    if summary["fds_max"] > summary["fds_min"] + 4:
        problems.append(f"file descriptors grow: {summary['fds_min']} to {summary['fds_max']}")
    if summary["shm_files_last"] > summary["shm_files_warm_first"] + 2:
        problems.append(f"shared-memory files grow: {summary['shm_files_warm_first']} "
                        f"to {summary['shm_files_last']}")
    summary["problems"] = problems
    print(json.dumps(summary, indent=2), flush=True)
    if a.report:
        Path(a.report).write_text(json.dumps({"summary": summary, "samples": samples}, indent=1))
    if problems:
        for p in problems:
            print(f"soak: {p}", file=sys.stderr)
        sys.exit(1)
    if not a.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
