"""The commands' answers to bad input: exit 2 and a line that says what and where."""
from pathlib import Path

import cv2
import numpy as np
import pytest

from noctiluca_capture.calibration import StereoCalibration
from noctiluca_capture.cli import main


@pytest.fixture
def folder(tmp_path):
    for side in ("left", "right"):
        (tmp_path / side).mkdir()
        cv2.imwrite(str(tmp_path / side / "0.png"), np.zeros((200, 300), np.uint8))
    StereoCalibration.ideal(600, (640, 480), 0.1).save(tmp_path / "cal.json")
    return tmp_path


@pytest.mark.parametrize("args, message", [
    (["stereo", "--left", "/dev/video97", "--right", "/dev/video98", "--calibration", "{d}/cal.json"],
     "/dev/video97: no such device"),
    (["stereo", "--pairs", "{d}", "--calibration", "{d}/none.json"], "none.json: cannot read"),
    (["stereo", "--pairs", "{d}"], "--calibration FILE is needed"),
    (["stereo", "--synthetic", "--pairs", "{d}"], "give one source"),
    (["stereo", "--left", "/dev/video97", "--calibration", "{d}/cal.json"], "--left needs --right"),
    (["stereo", "--pairs", "{d}", "--calibration", "{d}/cal.json", "--domain", "clitest", "--seconds", "5"],
     "a 300×200 image, the calibration is for 640×480"),
    (["stereo", "--synthetic", "--size", "320x240", "--step", "5"], "step 5"),
    (["stereo", "--synthetic", "--min-depth", "0.01"], "more than half their width"),
    (["calibrate-stereo", "--pairs", "{d}", "--board", "9by6"], "expected inner corners as COLUMNSxROWS"),
    (["align", "--image", "{d}/left/0.png"], "--calibration FILE (a stereo pair) or --intrinsics"),
    (["align", "--intrinsics", "1,2,3", "--image", "{d}/left/0.png"], "expected 4 finite numbers"),
    (["align", "--calibration", "{d}/cal.json", "--image", "{d}/left/0.png"], "300×200, the calibration is for 640×480"),
    (["board", "--out", "{d}/nowhere/b.png"], "cannot write the image"),
])
def test_bad_input_exits_2_and_says_what(folder, capsys, args, message):
    assert main([a.format(d=folder) for a in args]) == 2
    assert message in capsys.readouterr().err
    for f in Path("/dev/shm").glob("iox2_clitest_*"):
        f.unlink(missing_ok=True)


def test_board_writes_a_printable_board_that_align_finds(tmp_path, capsys):
    assert main(["board", "--out", str(tmp_path / "b.png")]) == 0
    assert "7x5 ChArUco board of DICT_4X4_50; print it so that one square measures 50 mm" in capsys.readouterr().out
    img = cv2.imread(str(tmp_path / "b.png"), cv2.IMREAD_GRAYSCALE)
    # Seen square-on, as printed: every inner corner is found.
    code = main(["align", "--intrinsics", f"2000,2000,{img.shape[1] / 2},{img.shape[0] / 2}", "--image", str(tmp_path / "b.png")])
    assert code == 0
    assert "board: 24 corners" in capsys.readouterr().out
