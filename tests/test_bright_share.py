"""The brightest-pixels split of rel L1 (studies/bright_share.py) on images whose answer is known."""

import numpy as np
import pytest
from _fake_run import make_fake_run

from studies.bright_share import bright_share, main


def test_known_split():
    ref = np.ones((10, 10, 3), np.float32)
    ref[3, 4] = 100.0  # one pixel of 100 is the brightest 1%
    approx = ref.copy()
    approx[3, 4] = 90.0   # error 10 per channel there
    approx[0, 0] = 1.5    # and 0.5 per channel elsewhere
    res = bright_share(ref, {"a": approx}, top=1)
    a = res["samplers"]["a"]
    assert res["bright_pixels"] == 1
    assert res["reference_share"] == pytest.approx(100 / (100 + 99))
    assert a["rel_l1"] == pytest.approx(10.5 / 199)
    assert a["bright_share"] == pytest.approx(10 / 10.5)
    assert a["rel_l1_rest"] == pytest.approx(0.5 / 99)


def test_command_on_a_run(tmp_path, capsys):
    lay = make_fake_run(tmp_path / "run", samplers=("dcm", "random"), seeds=1, checkpoints=(6, 10))
    assert main([str(lay.root), "--scene", "tiny", "--checkpoint", "6", "--format", "markdown"]) == 0
    out = capsys.readouterr().out
    assert "| dcm |" in out and "| random |" in out and "hold" in out
    assert main([str(lay.root), "--scene", "nope"]) == 2
    assert "no reference artifact for 'nope'" in capsys.readouterr().err
