"""`noctiluca-stereo`: the stereo capture program's commands.

    board             write a board to print (ChArUco for alignment, checkerboard for calibration)
    collect           take calibration pairs from the cameras whenever both see the checkerboard
    calibrate-stereo  calibrate the pair from a folder of pairs; writes the calibration file
    stereo            run the capture: match each pair, remove the background, publish points
    align             write the scene's camera → tank calibration from a ChArUco board's pose
    bench             frames per second per --step on 640×480 synthetic pairs (and, with
                      --engine, the capture-to-touched-cells latency)

Exit codes: 0 done, 1 a camera failed while running, 2 bad input (options, files, a board
that is not found), as `noctiluca` itself.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

from .align import AlignError, CharucoSpec, board_pose, camera_to_tank, write_scene
from .background import Background
from .calibration import (CalibrationError, Checkerboard, StereoCalibration, calibrate, pair_files, parse_pair,
                          read_grey)
from .contract import DEFAULT_SERVICE, ContractError, Publisher
from .matcher import MODES, MatchSettings, StereoMatcher
from .pipeline import StageTimes, StereoPipeline
from .sources import OneCamera, PairFolder, SideBySide, SourceError, SyntheticPair, TwoCameras


class UsageError(Exception):
    pass


def _floats(text: str, n: int, what: str) -> list[float]:
    try:
        v = [float(x) for x in text.split(",")]
    except ValueError:
        raise UsageError(f"{what} {text!r}: expected {n} numbers separated by commas")
    if len(v) != n or not all(np.isfinite(v)):
        raise UsageError(f"{what} {text!r}: expected {n} finite numbers separated by commas")
    return v


def _size(text: str) -> tuple[int, int]:
    w, h = parse_pair(text, "size", "WIDTHxHEIGHT, e.g. 640x480", UsageError)
    if not (16 <= w <= 8192 and 16 <= h <= 8192):
        raise UsageError(f"size {text!r}: 16…8192 pixels each way")
    return w, h


def _pair(text: str, what: str) -> tuple[int, int]:
    return parse_pair(text, what, "COLUMNSxROWS, e.g. 7x5", UsageError)


def _say(quiet: bool, msg: str) -> None:
    if not quiet:
        print(msg, file=sys.stderr, flush=True)


# --- board ------------------------------------------------------------------------------

def cmd_board(a) -> int:
    if a.square is None:
        a.square = 0.05 if a.kind == "charuco" else 0.025
    if a.kind == "charuco":
        spec = CharucoSpec(_pair(a.squares, "--squares"), a.square, a.marker, a.dictionary)
        img = spec.image(a.px_per_square, margin_px=a.px_per_square // 2)
        what = f"{spec.squares[0]}x{spec.squares[1]} ChArUco board of {spec.dictionary}"
    else:
        from .synthetic import checkerboard_texture
        inner = _pair(a.inner, "--inner")
        Checkerboard.parse(a.inner, a.square)
        img, _ = checkerboard_texture(inner, a.px_per_square, 0.5)
        what = f"checkerboard of {inner[0]}x{inner[1]} inner corners"
    if not cv2.imwrite(str(a.out), img):
        raise UsageError(f"{a.out}: cannot write the image (does the folder exist, is the suffix .png?)")
    print(f"{a.out}: {what}; print it so that one square measures {a.square * 1000:g} mm"
          + (f" and a marker {a.marker * 1000:g} mm" if a.kind == "charuco" else ""))
    return 0


# --- sources ----------------------------------------------------------------------------

def _source(a):
    size = _size(a.size) if a.size else None
    chosen = [x for x in ("left", "side_by_side", "pairs", "synthetic") if getattr(a, x, None)]
    if len(chosen) != 1:
        raise UsageError("give one source: --left L --right R, --side-by-side DEVICE, --pairs DIR or --synthetic")
    if a.left:
        if not a.right:
            raise UsageError("--left needs --right")
        return TwoCameras(a.left, a.right, size, a.fps)
    if a.side_by_side:
        return SideBySide(a.side_by_side, (2 * size[0], size[1]) if size else None, a.fps)
    if a.pairs:
        return PairFolder(a.pairs, a.fps or 30.0)
    s = size or (640, 480)
    return SyntheticPair(f=600.0 * s[0] / 640, size=s, fps=a.fps or 30.0,
                         frames=a.synthetic_frames, empty_frames=a.learn_frames)


def _calibration(a) -> StereoCalibration:
    if getattr(a, "synthetic", False) and not a.calibration:
        s = _size(a.size) if a.size else (640, 480)
        return StereoCalibration.ideal(600.0 * s[0] / 640, s, 0.1)
    if not a.calibration:
        raise UsageError("--calibration FILE is needed (`noctiluca-stereo calibrate-stereo` writes it)")
    return StereoCalibration.load(a.calibration)


# --- collect ----------------------------------------------------------------------------

def cmd_collect(a) -> int:
    board = Checkerboard.parse(a.board, a.square)
    out = Path(a.out)
    (out / "left").mkdir(parents=True, exist_ok=True)
    (out / "right").mkdir(parents=True, exist_ok=True)
    src = _source(a)
    taken, last = 0, 0.0
    _say(False, f"collect: hold the {a.board} checkerboard in view of both cameras, still, at a new angle "
                f"and distance for each of {a.count} pairs")
    try:
        while taken < a.count:
            got = src.read()
            if got is None:
                break
            left, right, _ = got
            if time.monotonic() - last < a.every:
                continue
            if board.find(left) is None or board.find(right) is None:
                continue
            name = f"{taken:03d}.png"
            cv2.imwrite(str(out / "left" / name), left)
            cv2.imwrite(str(out / "right" / name), right)
            taken += 1
            last = time.monotonic()
            _say(False, f"collect: pair {taken}/{a.count} ({name}); move the board")
    finally:
        src.close()
    print(f"{out}: {taken} pairs; next: noctiluca-stereo calibrate-stereo --pairs {out} --board {a.board} --square {a.square}")
    return 0


# --- calibrate-stereo -------------------------------------------------------------------

def cmd_calibrate(a) -> int:
    board = Checkerboard.parse(a.board, a.square)
    files = pair_files(a.pairs)
    pairs = [(read_grey(l), read_grey(r)) for l, r in files]
    cal, report = calibrate(pairs, board, [l.name for l, _ in files])
    for line in report:
        print(line)
    cal.save(a.out)
    print(f"{a.out}: {cal.size[0]}×{cal.size[1]}, baseline {cal.baseline * 1000:.1f} mm, "
          f"rectified focal length {cal.focal:.1f} px, RMS reprojection error {cal.rms:.3f} px")
    return 0


# --- stereo -----------------------------------------------------------------------------

def _settings(a) -> MatchSettings:
    s = MatchSettings(min_depth=a.min_depth, max_depth=a.max_depth, block=a.block,
                      uniqueness=a.uniqueness, texture=a.texture, mode=a.mode)
    try:
        s.check()
    except ValueError as e:
        raise UsageError(str(e))
    return s


def _pipeline(a, cal: StereoCalibration, fps: float) -> StereoPipeline:
    try:
        matcher = StereoMatcher(cal, _settings(a), a.step)
    except ValueError as e:
        raise UsageError(str(e))
    background = None if a.no_background else Background(
        matcher.focal_baseline, learn_frames=a.learn_frames, margin=a.margin,
        refresh=a.refresh, absorb=a.absorb, fps=fps)
    return StereoPipeline(matcher, background)


class _Stop:
    def __init__(self):
        self.stop = False
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self._set)

    def _set(self, *_):
        self.stop = True


def cmd_stereo(a) -> int:
    cal = _calibration(a)
    fps = a.fps or 30.0
    pipeline = _pipeline(a, cal, fps)
    src = _source(a)
    stop = _Stop()
    w, h = pipeline.matcher.size
    publisher = Publisher(a.service, max_points=w * h, domain=a.domain, sensor_id=a.sensor_id, nominal_fps=fps)
    _say(a.quiet, f"stereo: {cal.size[0]}×{cal.size[1]} matched at {w}×{h} (step {a.step}), disparities "
                  f"{pipeline.matcher.min_disparity}…{pipeline.matcher.min_disparity + pipeline.matcher.num_disparities} "
                  f"(depth {a.min_depth}…{a.max_depth} m), publishing on {a.service!r}"
                  + (f" in domain {a.domain!r}" if a.domain else ""))
    if pipeline.background:
        _say(a.quiet, f"stereo: learning the background over {a.learn_frames} frames: keep the view clear")
    start = time.monotonic()
    window_t, window_n, window_pts, window_lat = start, 0, 0, 0.0
    code = 0
    try:
        while not stop.stop:
            if a.seconds and time.monotonic() - start >= a.seconds:
                break
            if a.frames and publisher.frames >= a.frames:
                break
            got = src.read()
            if got is None:
                break
            left, right, t_ns = got
            learning = pipeline.background is not None and not pipeline.background.learned
            try:
                pts = pipeline.process(left, right)
            except ValueError as e:  # images that do not fit the calibration
                print(f"error: {e}", file=sys.stderr)
                code = 2
                break
            if learning:
                continue
            publisher.send(pts, t_ns)
            window_n += 1
            window_pts += len(pts)
            window_lat += (time.time_ns() - t_ns) * 1e-6
            now = time.monotonic()
            if now - window_t >= a.report_every:
                ms = pipeline.times.mean_ms()
                _say(a.quiet, f"stereo: {window_n / (now - window_t):.1f} fps, {window_pts // max(window_n, 1)} points "
                              f"a frame, latency {window_lat / max(window_n, 1):.1f} ms grab→sent (rectify "
                              f"{ms['rectify']:.1f}, match {ms['match']:.1f}, background {ms['background']:.1f}, "
                              f"points {ms['points']:.1f} ms)")
                window_t, window_n, window_pts, window_lat = now, 0, 0, 0.0
                pipeline.times = StageTimes()
    except SourceError as e:
        print(f"error: {e}", file=sys.stderr)
        code = 1
    finally:
        src.close()
        publisher.close()
    _say(a.quiet, f"stereo: {publisher.frames} frames sent")
    return code


# --- align ------------------------------------------------------------------------------

def _one_image(a, cal: StereoCalibration | None):
    """The image the board is found in, and the intrinsics of the frame the points are in."""
    size = _size(a.size) if a.size else None
    if a.image:
        img, where = read_grey(Path(a.image)), a.image
    elif a.side_by_side:
        src = SideBySide(a.side_by_side, (2 * size[0], size[1]) if size else None)
        img, where = _settled(src), a.side_by_side
    elif a.device:
        src = OneCamera(a.device, size)
        img, where = _settled(src), a.device
    else:
        raise UsageError("give the board's image: --image FILE, --device DEVICE (a depth camera's infrared or colour node) or --side-by-side DEVICE")
    if cal is not None:
        # The stereo source's points are in the rectified left camera: find the board there.
        if (img.shape[1], img.shape[0]) != tuple(cal.size):
            raise UsageError(f"{where}: {img.shape[1]}×{img.shape[0]}, the calibration is for {cal.size[0]}×{cal.size[1]}")
        (m1, m2), _ = cal.rectify_maps()
        img = cv2.remap(img, m1, m2, cv2.INTER_LINEAR)
        return img, cal.P1[:, :3], np.zeros(5), where
    if not a.intrinsics:
        raise UsageError("give the camera: --calibration FILE (a stereo pair) or --intrinsics fx,fy,cx,cy (a depth camera)")
    fx, fy, cx, cy = _floats(a.intrinsics, 4, "--intrinsics")
    K = np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]])
    D = np.array(_floats(a.distortion, 5, "--distortion")) if a.distortion else np.zeros(5)
    return img, K, D, where


def _settled(src):
    """A camera's fifth frame (the exposure settles), its left view for a stereo source."""
    try:
        for _ in range(5):
            got = src.read()
            if got is None:
                raise SourceError("the recording ended before a frame")
        return got[0]
    finally:
        src.close()


def cmd_align(a) -> int:
    cal = StereoCalibration.load(a.calibration) if a.calibration else None
    img, K, D, where = _one_image(a, cal)
    spec = CharucoSpec(_pair(a.squares, "--squares"), a.square, a.marker, a.dictionary)
    pose = board_pose(img, K, D, spec, where)
    origin = _floats(a.board_origin, 3, "--board-origin")
    rot = _floats(a.board_rotation_deg, 3, "--board-rotation-deg")
    tank = camera_to_tank(pose, rot, origin)
    distance = float(np.linalg.norm(pose.translation))
    print(f"board: {pose.corners} corners, {distance:.3f} m from the camera, reprojection error {pose.rms_px:.2f} px")
    camera_in_tank = tank.translation
    print(f"camera: at [{camera_in_tank[0]:.3f}, {camera_in_tank[1]:.3f}, {camera_in_tank[2]:.3f}] m in the tank")
    table = "[stereo.calibration]" if a.sensor_id is None else f"[[stereo.sensor]] id = {a.sensor_id}"
    print(table)
    for line in tank.toml_lines():
        print(line)
    if a.scene:
        comment = (f"noctiluca-stereo align, {time.strftime('%Y-%m-%d %H:%M')}: {pose.corners} board corners in "
                   f"{Path(where).name}, {pose.rms_px:.2f} px")
        print(f"{a.scene}: " + write_scene(Path(a.scene), tank, a.sensor_id, comment))
        print(f"check it: noctiluca calibrate {a.scene}")
    return 0


# --- bench ------------------------------------------------------------------------------

def cmd_bench(a) -> int:
    size = _size(a.size)
    steps = [int(s) for s in a.steps.split(",")]
    src = SyntheticPair(f=600.0 * size[0] / 640, size=size, fps=0, frames=a.views, empty_frames=a.learn_frames)
    cal = StereoCalibration.ideal(600.0 * size[0] / 640, size, 0.1)
    results = []
    for step in steps:
        a.step = step
        pipeline = _pipeline(a, cal, 30.0)
        src.k = 0
        for _ in range(a.learn_frames):
            left, right, _ = src.read()
            pipeline.process(left, right)
        pipeline.times = StageTimes()
        n_pts = 0
        t0 = time.perf_counter()
        for _ in range(a.frames):
            left, right, _ = src.read()
            n_pts += len(pipeline.process(left, right))
        dt = time.perf_counter() - t0
        row = {"step": step, "matched": f"{pipeline.matcher.size[0]}x{pipeline.matcher.size[1]}",
               "disparities": pipeline.matcher.num_disparities, "fps": a.frames / dt,
               "ms_per_frame": 1e3 * dt / a.frames, "points": n_pts // a.frames, "stage_ms": pipeline.times.mean_ms()}
        if a.engine:
            row.update(_engine_latency(a, step))
        results.append(row)
    if a.json:
        print(json.dumps(results, indent=1))
        return 0
    print(f"stereo capture, {size[0]}×{size[1]} synthetic pairs, {a.frames} frames per step, one process")
    head = "| --step | matched at | disparities | fps | ms/frame | rectify | match | background | points | points/frame |"
    if a.engine:
        head += " frames received/s | capture → touched cells, ms (mean / max) |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for r in results:
        s = r["stage_ms"]
        line = (f"| {r['step']} | {r['matched']} | {r['disparities']} | {r['fps']:.1f} | {r['ms_per_frame']:.1f} | "
                f"{s['rectify']:.1f} | {s['match']:.1f} | {s['background']:.1f} | {s['points']:.1f} | {r['points']} |")
        if a.engine:
            line += f" {r['received_fps']:.1f} | {r['latency_ms']:.1f} / {r['latency_max_ms']:.1f} |"
        print(line)
    return 0


def _engine_latency(a, step: int) -> dict:
    """Runs the capture (this program, `stereo --synthetic`) beside the engine on a scene that
    sees its ball, and reads the engine's capture → touched-cells latency (`stereo.latency_ms`)."""
    domain = f"bench{os.getpid()}s{step}"
    with tempfile.TemporaryDirectory() as tmp:
        scene = Path(tmp) / "bench_stereo.toml"
        scene.write_text(BENCH_SCENE.format(domain=domain))
        stats = Path(tmp) / "stats.json"
        capture = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve().parent.parent / "noctiluca-stereo"), "stereo", "--synthetic",
             "--size", a.size, "--step", str(step), "--domain", domain, "--seconds", str(a.engine_seconds + 30),
             "--synthetic-frames", str(a.views), "--learn-frames", str(a.learn_frames), "--report-every", "1000"],
            stderr=subprocess.PIPE, stdout=subprocess.DEVNULL, text=True)
        try:
            # The capture renders its views first: start the engine once it publishes.
            for line in capture.stderr:
                if "publishing on" in line:
                    break
            else:
                raise UsageError(f"the capture program ended before it published (exit {capture.wait()})")
            engine = subprocess.run(
                [a.engine, "run", str(scene), "--headless", "--realtime", "--seconds", str(a.engine_seconds),
                 "--stats", str(stats), "-q"], capture_output=True, text=True, timeout=a.engine_seconds * 4 + 120)
        finally:
            capture.terminate()
            capture.communicate(timeout=30)
            # The bench's private domain leaves iceoryx2's per-domain file behind.
            for f in Path("/dev/shm").glob(f"iox2_{domain}_*"):
                f.unlink(missing_ok=True)
        if engine.returncode != 0 or not stats.exists():
            raise UsageError(f"the engine failed ({engine.returncode}): {engine.stderr[-400:]}")
        d = json.loads(stats.read_text())
        lat = d.get("values", {}).get("stereo.latency_ms", {})
        frames = d.get("counts", {}).get("stereo.frames", 0)
        return {"latency_ms": lat.get("mean", float("nan")), "latency_max_ms": lat.get("max", float("nan")),
                "received_fps": frames / max(d.get("wall_s", a.engine_seconds), 1e-9)}


# The bench's engine scene: water in a tank the synthetic camera looks down into from 1.2 m,
# so its ball (1.0 m in front) is in the water (camera x → tank x, camera z → tank −y).
BENCH_SCENE = """name = "stereo capture bench"
effects = ["water", "stereo"]
[tank]
max = [1.2, 0.4, 0.4]
[water]
solver = "pbf"
spacing = 0.03
[[water.block]]
max = [1.2, 0.24, 0.4]
[stereo]
domain = "{domain}"
[stereo.calibration]
rotation_deg = [90.0, 0.0, 0.0]
translation = [0.6, 1.2, 0.2]
"""


# --- the command line -------------------------------------------------------------------

def _add_source(p, calibration=True):
    g = p.add_argument_group("source (one of)")
    g.add_argument("--left", help="left camera: /dev/videoN, an index, or a video file recorded from it")
    g.add_argument("--right", help="right camera, as --left")
    g.add_argument("--side-by-side", metavar="DEVICE",
                   help="one camera whose frame holds both views, left half left (or a video file of it)")
    g.add_argument("--pairs", metavar="DIR", help="replay the images DIR/left/NAME, DIR/right/NAME (looping)")
    g.add_argument("--synthetic", action="store_true", help="a rendered pair watching a ball circle (no camera needed)")
    p.add_argument("--size", metavar="WxH", help="each camera's image size (side by side: each half's)")
    p.add_argument("--fps", type=float, help="the cameras' frame rate (default: theirs; replay 30)")
    if calibration:
        p.add_argument("--calibration", metavar="FILE", help="the pair's calibration (calibrate-stereo writes it)")


def _add_matching(p):
    g = p.add_argument_group("matching")
    g.add_argument("--step", type=int, default=2, help="match at 1/STEP of the resolution (1, 2, 3, 4, 6, 8; default 2)")
    g.add_argument("--min-depth", type=float, default=0.4, help="nearest surface matched, m (default 0.4)")
    g.add_argument("--max-depth", type=float, default=2.5, help="farthest, m (default 2.5)")
    g.add_argument("--block", type=int, default=5, help="SGBM block size, odd (default 5)")
    g.add_argument("--uniqueness", type=int, default=10, help="SGBM uniqueness ratio, %% (default 10)")
    g.add_argument("--texture", type=float, default=6.0, help="grey-level std dev for confidence 1 (default 6)")
    g.add_argument("--mode", choices=sorted(MODES), default="sgbm3way", help="SGBM's mode (default sgbm3way, the fastest)")
    g = p.add_argument_group("background")
    g.add_argument("--no-background", action="store_true", help="send every matched point")
    g.add_argument("--learn-frames", type=int, default=30, help="frames the background is learned from (default 30)")
    g.add_argument("--margin", type=float, default=0.05, help="nearer than the background by this is foreground, m (default 0.05)")
    g.add_argument("--refresh", type=float, default=10.0, help="the background's time constant, s (default 10)")
    g.add_argument("--absorb", type=float, default=120.0, help="what stays still this long joins the background, s (default 120)")


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="noctiluca-stereo", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    sub = ap.add_subparsers(dest="command", required=True)

    p = sub.add_parser("board", help="write a board image to print")
    p.add_argument("--kind", choices=["charuco", "checkerboard"], default="charuco")
    p.add_argument("--squares", default="7x5", help="ChArUco squares, COLUMNSxROWS (default 7x5: 35 × 25 cm, A3)")
    p.add_argument("--inner", default="9x6", help="checkerboard inner corners, COLUMNSxROWS (default 9x6)")
    p.add_argument("--square", type=float, help="a square's edge as printed, m (default ChArUco 0.05, checkerboard 0.025)")
    p.add_argument("--marker", type=float, default=0.037, help="a ChArUco marker's edge as printed, m (default 0.037)")
    p.add_argument("--dictionary", default="DICT_4X4_50")
    p.add_argument("--px-per-square", type=int, default=200)
    p.add_argument("--out", type=Path, required=True)
    p.set_defaults(run=cmd_board)

    p = sub.add_parser("collect", help="take checkerboard pairs for calibrate-stereo")
    _add_source(p, calibration=False)
    p.add_argument("--board", default="9x6", help="inner corners, COLUMNSxROWS (default 9x6)")
    p.add_argument("--square", type=float, default=0.025, help="a square's edge, m (default 0.025)")
    p.add_argument("--count", type=int, default=15, help="pairs to take (default 15)")
    p.add_argument("--every", type=float, default=2.0, help="at least this many seconds apart (default 2)")
    p.add_argument("--out", required=True, help="folder for left/ and right/")
    p.set_defaults(run=cmd_collect, learn_frames=0, synthetic_frames=24)

    p = sub.add_parser("calibrate-stereo", help="calibrate the pair from checkerboard pairs")
    p.add_argument("--pairs", required=True, help="folder with left/NAME and right/NAME images")
    p.add_argument("--board", default="9x6", help="inner corners, COLUMNSxROWS (default 9x6)")
    p.add_argument("--square", type=float, default=0.025, help="a square's edge, m (default 0.025)")
    p.add_argument("--out", default="stereo.json", help="the calibration file (default stereo.json)")
    p.set_defaults(run=cmd_calibrate)

    p = sub.add_parser("stereo", help="run the capture and publish points")
    _add_source(p)
    _add_matching(p)
    p.add_argument("--service", default=DEFAULT_SERVICE)
    p.add_argument("--domain", default="", help="iceoryx2 domain (the scene's stereo.domain)")
    p.add_argument("--sensor-id", type=int, default=0)
    p.add_argument("--seconds", type=float, default=0, help="stop after this many seconds (0: run until stopped)")
    p.add_argument("--frames", type=int, default=0, help="stop after this many frames sent")
    p.add_argument("--synthetic-frames", type=int, default=24, help="views of the synthetic ball's orbit")
    p.add_argument("--report-every", type=float, default=5.0, help="print the rate and latency every this many s")
    p.add_argument("-q", "--quiet", action="store_true")
    p.set_defaults(run=cmd_stereo)

    p = sub.add_parser("align", help="camera → tank calibration from a ChArUco board")
    p.add_argument("--calibration", metavar="FILE", help="a stereo pair's calibration: the board is found in its rectified left image")
    p.add_argument("--intrinsics", metavar="FX,FY,CX,CY", help="a depth camera's intrinsics (as noctiluca-capture depth takes)")
    p.add_argument("--distortion", metavar="K1,K2,P1,P2,K3", help="its distortion (default none)")
    p.add_argument("--image", help="an image of the board (the left camera's, or the depth camera's infrared/colour)")
    p.add_argument("--device", help="take the image from this camera instead")
    p.add_argument("--side-by-side", metavar="DEVICE", help="take it from a side-by-side camera's left half")
    p.add_argument("--size", metavar="WxH")
    p.add_argument("--squares", default="7x5", help="ChArUco squares, COLUMNSxROWS (default 7x5)")
    p.add_argument("--square", type=float, default=0.05, help="a square's edge as printed, m (default 0.05)")
    p.add_argument("--marker", type=float, default=0.037, help="a marker's edge as printed, m (default 0.037)")
    p.add_argument("--dictionary", default="DICT_4X4_50")
    p.add_argument("--board-origin", default="0,0,0", help="where the board's origin corner is in the tank, m (default 0,0,0)")
    p.add_argument("--board-rotation-deg", default="90,0,0",
                   help="board axes → tank axes, about x then y then z (default 90,0,0: flat on the floor, face up, its "
                        "columns along tank x and its rows along tank z)")
    p.add_argument("--scene", help="write the result into this scene file (kept as SCENE.bak)")
    p.add_argument("--sensor-id", type=int, help="write the [[stereo.sensor]] of this id, not [stereo.calibration]")
    p.set_defaults(run=cmd_align)

    p = sub.add_parser("bench", help="capture cost per --step on synthetic pairs")
    _add_matching(p)
    p.add_argument("--size", default="640x480")
    p.add_argument("--steps", default="1,2,4")
    p.add_argument("--frames", type=int, default=60, help="frames timed per step")
    p.add_argument("--views", type=int, default=12, help="distinct synthetic views (rendered once)")
    p.add_argument("--engine", help="a noctiluca binary: also measure capture → touched cells in the engine")
    p.add_argument("--engine-seconds", type=float, default=10.0)
    p.add_argument("--json", action="store_true")
    p.set_defaults(run=cmd_bench, learn_frames=5)
    return ap


def main(argv=None) -> int:
    a = parser().parse_args(argv)
    try:
        return a.run(a)
    except (UsageError, CalibrationError, AlignError, SourceError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except ContractError as e:
        print(f"error: {e}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 0
