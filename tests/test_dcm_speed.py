"""``studies.dcm_speed``: DCM's bookkeeping and reconstruct() times against the targets, for any spelling of dcm."""

import pytest

from studies.dcm_speed import main


def test_dcm_speed_times_a_spelling_of_dcm(capsys):
    assert main(["--rows", "64", "--cols", "96", "--no-render", "--sampler", "dcm[tail=6]"]) == 0
    out = capsys.readouterr().out
    assert "sampler dcm[tail=6]; work image 64x96" in out
    assert "start_tail" in out  # the tail began before the end of the 4x4 blocks
    assert "one reconstruct(): best" in out and "target <= 100 ms" in out


@pytest.mark.parametrize("spec", ["painter", "dcm+fsr", "dcm[nope=1]"])
def test_dcm_speed_refuses_what_is_not_dcm(spec, capsys):
    with pytest.raises(SystemExit) as e:
        main(["--rows", "64", "--cols", "96", "--no-render", "--sampler", spec])
    assert e.value.code == 2
    assert "--sampler" in capsys.readouterr().err
