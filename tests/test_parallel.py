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


def _sleep_and_say(job):
    """job = (folder, k): write this worker's pid, then sleep far longer than the test waits."""
    import time

    folder, k = job
    (Path(folder) / f"worker{k}.pid").write_text(str(os.getpid()))
    time.sleep(120)
    return k


def test_workers_end_when_their_parent_is_killed(tmp_path):
    """A `kill -9` of the parent (nothing in it can clean up) must not leave its workers running."""
    import signal
    import subprocess
    import sys
    import time

    code = ("import sys; from tests.test_parallel import _sleep_and_say; from mov3d.datasets.parallel import "
            f"run_parallel; run_parallel(_sleep_and_say, [({str(tmp_path)!r}, k) for k in range(2)], 2, print)")
    parent = subprocess.Popen([sys.executable, "-c", code], cwd=Path(__file__).resolve().parents[1])
    try:
        deadline = time.time() + 60
        while len(list(tmp_path.glob("worker*.pid"))) < 2 and time.time() < deadline:
            time.sleep(0.2)
        pids = [int(p.read_text()) for p in tmp_path.glob("worker*.pid")]
        assert len(pids) == 2, "the workers did not start"
        parent.send_signal(signal.SIGKILL)
        parent.wait(10)

        def alive(pid):
            try:
                with open(f"/proc/{pid}/stat") as f:
                    return f.read().split(")")[-1].split()[0] != "Z"  # a zombie has ended
            except FileNotFoundError:
                return False

        deadline = time.time() + 20
        while any(alive(p) for p in pids) and time.time() < deadline:
            time.sleep(0.2)
        assert not any(alive(p) for p in pids)
    finally:
        if parent.poll() is None:
            parent.kill()
