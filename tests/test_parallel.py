"""The worker pool of synth and preprocess (datasets.parallel.run_parallel): a worker that dies in native
code (os._exit stands in for a segfault) costs a restart, not a hang; a job's own error is raised as it is."""

import os
from pathlib import Path

import pytest

from mov3d.datasets.parallel import run_parallel
from mov3d.errors import MovError


def _square_or_die(job):
    """job = (x, marker folder, how to die): x*x, unless x == 3 and the worker is to die (once: the
    marker file records that it did, always: every time)."""
    x, folder, mode = job
    if x == 3 and mode != "never":
        marker = Path(folder) / "died"
        if mode == "always" or not marker.exists():
            marker.touch()
            os._exit(1)
    if x == 5 and mode == "raise":
        raise ValueError("five is not allowed")
    return x * x


def test_a_dead_worker_costs_a_restart_not_a_hang(tmp_path):
    got = []
    deaths = run_parallel(_square_or_die, [(x, str(tmp_path), "once") for x in range(8)], 2, got.append)
    assert sorted(got) == [x * x for x in range(8)]  # every job's result, each once
    assert deaths == 1 and (tmp_path / "died").exists()
    got.clear()
    assert run_parallel(_square_or_die, [(x, str(tmp_path), "never") for x in range(4)], 2, got.append) == 0
    assert sorted(got) == [0, 1, 4, 9]


def test_a_job_made_on_disk_before_its_worker_died_is_not_made_again(tmp_path):
    """``made`` says a job is done although its result never arrived (the worker died after writing)."""
    got = []
    deaths = run_parallel(_square_or_die, [(x, str(tmp_path), "always") for x in range(6)], 2, got.append,
                          made=lambda job: job[0] == 3)
    assert deaths == 1 and sorted(got) == [0, 1, 4, 16, 25]


def test_a_worker_that_always_dies_is_one_clear_error(tmp_path):
    with pytest.raises(MovError, match="died 3 times"):
        run_parallel(_square_or_die, [(x, str(tmp_path), "always") for x in range(5)], 2, lambda r: None,
                     max_restarts=2)


def test_a_jobs_own_error_is_raised_as_it_is(tmp_path):
    with pytest.raises(ValueError, match="five"):
        run_parallel(_square_or_die, [(x, str(tmp_path), "raise") for x in range(10)], 2, lambda r: None)
