"""Kill trials (the fast slice of scripts/kill_trials.sh): training and a shape bank, SIGKILLed at random
moments, resume and end bit-identical to an uninterrupted run, with no file left half-written."""

import pytest

from mov3d.testing.kill import main


@pytest.mark.parametrize("kind", ["train", "bank"])
def test_killed_runs_resume_bit_identical(kind, tmp_path, capsys):
    import json

    code = main(["--trials", "2", "--kinds", kind, "--work", str(tmp_path), "--seed", "1"])
    result = json.loads(capsys.readouterr().out)[0]
    assert result["killed"] >= 1, result  # at least one trial was really interrupted
    assert result["none_half_written"] and result["all_identical"], result
    assert code == 0
