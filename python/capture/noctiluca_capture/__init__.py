"""Noctiluca's stereo capture: two ordinary cameras (or one side-by-side camera) as a
point-cloud source for the installation, with stereo calibration and camera-to-tank
alignment. Run `python3 python/capture/noctiluca-stereo --help`."""
