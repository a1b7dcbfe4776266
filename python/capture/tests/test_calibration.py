"""Stereo calibration from synthetic checkerboard views of a pair with a known baseline."""
import json

import numpy as np
import pytest

from noctiluca_capture.align import rotation_xyz
from noctiluca_capture.calibration import (
    CalibrationError, Checkerboard, StereoCalibration, calibrate, pair_files)
from noctiluca_capture.cli import main
from noctiluca_capture.synthetic import Camera, board_view, checkerboard_texture

BOARD = Checkerboard((9, 6), 0.03)
BASELINE = 0.08
PX = 40  # texture pixels per square


def pair_cameras():
    K = np.array([[700.0, 0, 322.0], [0, 702.0, 236.0], [0, 0, 1]])
    D = np.array([-0.08, 0.02, 0.0005, -0.0003, 0.0])
    left = Camera(K, (640, 480), D)
    # The right camera: 8 cm to the right, turned 1.5° towards the left one.
    turn = rotation_xyz([0.3, -1.5, 0.2])
    right = Camera(K * [[1.01], [1.01], [1]], (640, 480), D * 0.8, rotation=turn,
                   position=np.array([BASELINE, 0.002, -0.001]))
    return left, right


def views(count=12, seed=1):
    """Checkerboard pairs at several angles and distances (0.5–0.9 m)."""
    tex, origin = checkerboard_texture(BOARD.inner, PX)
    left, right = pair_cameras()
    rng = np.random.default_rng(seed)
    out = []
    # The board's first inner corner is its origin: one square (the margin) plus one.
    origin_px = ((1 - origin) * PX, (1 - origin) * PX)
    centre = np.array([4 * BOARD.square, 2.5 * BOARD.square, 0])
    for _ in range(count):
        rot = rotation_xyz(rng.uniform([-30, -30, -15], [30, 30, 15]))
        pos = np.array([BASELINE / 2, 0, 0]) + rng.uniform([-0.08, -0.06, 0.5], [0.08, 0.06, 0.9]) - rot @ centre
        out.append(tuple(board_view(tex, BOARD.square / PX, origin_px, rot, pos, cam) for cam in (left, right)))
    return out


@pytest.fixture(scope="module")
def pairs():
    return views()


def test_checkerboard_views_recover_a_known_baseline_within_one_percent(pairs):
    cal, report = calibrate(pairs, BOARD)
    assert abs(cal.baseline - np.linalg.norm([BASELINE, 0.002, -0.001])) < 0.01 * BASELINE, cal.baseline
    assert cal.rms < 0.5, report
    assert abs(cal.K1[0, 0] - 700) < 7 and abs(cal.K2[0, 0] - 707) < 7
    # Rectified, the right camera sits on the left one's x axis.
    assert cal.P2[0, 3] < 0 and abs(cal.P2[1, 3]) < 1e-6


def test_a_calibration_file_reads_back_as_written(pairs, tmp_path):
    cal, _ = calibrate(pairs[:6], BOARD)
    cal.save(tmp_path / "stereo.json")
    back = StereoCalibration.load(tmp_path / "stereo.json")
    for k in ("K1", "D1", "K2", "D2", "R", "T", "R1", "R2", "P1", "P2", "Q"):
        np.testing.assert_allclose(getattr(back, k), getattr(cal, k))
    assert back.size == cal.size and back.rms == pytest.approx(cal.rms)


def test_pairs_without_a_whole_board_are_named_and_too_few_refused(pairs):
    blank = np.full((480, 640), 128, np.uint8)
    bad = [pairs[0], (blank, pairs[1][1]), (pairs[2][0], blank)]
    with pytest.raises(CalibrationError) as e:
        calibrate(bad, BOARD, ["a.png", "b.png", "c.png"])
    text = str(e.value)
    assert "1 usable pair(s) of 3, at least 3 needed" in text
    assert "b.png: skipped: no 9×6 checkerboard in the left image" in text
    assert "c.png: skipped: no 9×6 checkerboard in the right image" in text


def test_images_of_two_sizes_are_refused(pairs):
    small = (pairs[1][0][:400], pairs[1][1][:400])
    with pytest.raises(CalibrationError, match="pair 1: 640×400, the first pair was 640×480"):
        calibrate([pairs[0], small, pairs[2]], BOARD)


@pytest.mark.parametrize("edit, message", [
    (lambda d: d.pop("K1"), "missing field 'K1'"),
    (lambda d: d.update(T=[1, 2]), "field 'T' has shape [2], expected [3]"),
    (lambda d: d.update(format="x"), "not a stereo calibration"),
    (lambda d: d.update(image_size=[640]), "field 'image_size'"),
    (lambda d: d["P2"][0].__setitem__(3, 5.0), "are the cameras swapped"),
])
def test_a_bad_calibration_file_says_which_field(tmp_path, edit, message):
    StereoCalibration.ideal(600, (640, 480), 0.1).save(tmp_path / "c.json")
    d = json.loads((tmp_path / "c.json").read_text())
    edit(d)
    (tmp_path / "c.json").write_text(json.dumps(d))
    with pytest.raises(CalibrationError, match=message.replace("[", r"\[").replace("(", r"\(")) as e:
        StereoCalibration.load(tmp_path / "c.json")
    assert str(tmp_path / "c.json") in str(e.value)


def test_calibrate_stereo_reads_a_capture_folder_and_writes_the_file(pairs, tmp_path, capsys):
    import cv2
    for side in ("left", "right"):
        (tmp_path / "pairs" / side).mkdir(parents=True)
    for k, (a, b) in enumerate(pairs[:8]):
        cv2.imwrite(str(tmp_path / "pairs" / "left" / f"{k:03d}.png"), a)
        cv2.imwrite(str(tmp_path / "pairs" / "right" / f"{k:03d}.png"), b)
    out = tmp_path / "stereo.json"
    code = main(["calibrate-stereo", "--pairs", str(tmp_path / "pairs"), "--board", "9x6", "--square", "0.03",
                 "--out", str(out)])
    assert code == 0
    assert "baseline 80.0 mm" in capsys.readouterr().out
    assert StereoCalibration.load(out).pairs == 8
    # A folder without right/ images is bad input (exit 2), and says what is missing.
    (tmp_path / "pairs" / "right" / "003.png").unlink()
    assert main(["calibrate-stereo", "--pairs", str(tmp_path / "pairs"), "--out", str(out)]) == 2
    assert "no image for 003.png" in capsys.readouterr().err
    with pytest.raises(CalibrationError, match="no such folder"):
        pair_files(tmp_path / "nowhere")
