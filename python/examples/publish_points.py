"""Publish point clouds to the Noctiluca engine from Python (the stereo contract).

A capture program in Python: here a synthetic hand circling in the water; replace
`frame_points` with your camera's depth → points conversion. Needs `pip install iceoryx2 numpy`.

    python3 python/examples/publish_points.py --frames 300

The layouts, type names and service settings are the contract (README, "Stereo contract"):
`python/capture/noctiluca_capture/contract.py` declares them, as the engine's must match.
"""
import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

# The contract's types and calls live in the stereo capture package beside this folder.
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "capture"))
from noctiluca_capture.contract import open_publisher, send_frame  # noqa: E402


def frame_points(t: float, n: int, rng: np.random.Generator) -> np.ndarray:
    """A hand-sized blob circling in the default tank; (n, 4) float32 x, y, z, confidence."""
    c = np.array([0.6 + 0.15 * math.cos(math.pi * t), 0.15, 0.2 + 0.08 * math.sin(math.pi * t)])
    p = c + rng.normal(0.0, 1.0, (n, 3)) * np.array([0.04, 0.015, 0.05])
    return np.hstack([p, np.ones((n, 1))]).astype(np.float32)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--service", default="noctiluca/stereo/points")
    ap.add_argument("--domain", default="", help="iceoryx2 domain (the scene's stereo.domain)")
    ap.add_argument("--sensor-id", type=int, default=0)
    ap.add_argument("--frames", type=int, default=300)
    ap.add_argument("--points", type=int, default=5000)
    ap.add_argument("--fps", type=float, default=30.0)
    ap.add_argument("--bad-every", type=int, default=0, help="put NaN points in every Nth frame (tests)")
    a = ap.parse_args()
    node, svc, publisher = open_publisher(a.service, a.points, a.domain)
    rng = np.random.default_rng(1)
    start = time.monotonic()
    try:
        for k in range(a.frames):
            pts = frame_points(time.monotonic() - start, a.points, rng)
            if a.bad_every and k % a.bad_every == 0:
                pts[:10, 0] = np.nan
            send_frame(publisher, pts, sensor_id=a.sensor_id, frame=k, capture_ns=time.time_ns(),
                       nominal_fps=a.fps)
            time.sleep(max(0.0, start + (k + 1) / a.fps - time.monotonic()))
    finally:
        # Drop the ports before the node (docs/pitfalls.md).
        del publisher, svc, node


if __name__ == "__main__":
    main()
