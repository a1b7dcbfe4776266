"""Receive Noctiluca's sound parameters (OSC) and print them, or drive your own synth.

    pip install python-osc
    python3 python/examples/osc_receiver.py --port 57120

Then run a scene with the `sound` effect targeting this port (the default target is
127.0.0.1:57120, SuperCollider's language port: stop sclang first or pick another port).
The address space is documented in the README ("Sound").
"""
import argparse
import threading
import time

from pythonosc import dispatcher, osc_server


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--port", type=int, default=57120)
    ap.add_argument("--prefix", default="/noctiluca")
    ap.add_argument("--seconds", type=float, default=0.0, help="stop after this long (0: never)")
    a = ap.parse_args()

    latest: dict[str, tuple] = {}

    def remember(address: str, *args) -> None:
        latest[address[len(a.prefix):]] = args

    d = dispatcher.Dispatcher()
    d.map(f"{a.prefix}/*", remember)
    d.map(f"{a.prefix}/*/*", remember)
    server = osc_server.ThreadingOSCUDPServer((a.host, a.port), d)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    print(f"listening on {a.host}:{a.port}", flush=True)
    start = time.monotonic()
    try:
        while not a.seconds or time.monotonic() - start < a.seconds:
            time.sleep(0.5)
            if latest:
                g = latest.get("/glow/mean", (0.0,))[0]
                n = latest.get("/glow/count", (0,))[0]
                v = latest.get("/flow/mean", (0.0,))[0]
                t = latest.get("/touch/count", (0,))[0]
                # Map the light to a pitch, the flow to a loudness: a starting point for a patch.
                print(f"glow {g:.3f} ({n} particles)  flow {v:.3f} m/s  touches {t}", flush=True)
    finally:
        server.shutdown()


if __name__ == "__main__":
    main()
