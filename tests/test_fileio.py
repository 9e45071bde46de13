import pytest

from mov3d.errors import MovError
from mov3d.fileio import atomic_dir, atomic_file


def test_atomic_file_replaces_only_on_success(tmp_path):
    target = tmp_path / "f.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), atomic_file(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("crash while writing")
    assert target.read_text() == "old"
    assert [p.name for p in tmp_path.iterdir()] == ["f.txt"]  # no temporary left behind
    with atomic_file(target) as tmp:
        tmp.write_text("new")
    assert target.read_text() == "new"


def test_atomic_dir_new_and_existing(tmp_path):
    target = tmp_path / "d"
    with pytest.raises(RuntimeError), atomic_dir(target) as tmp:
        (tmp / "a").write_text("1")
        raise RuntimeError("boom")
    assert not target.exists() and list(tmp_path.iterdir()) == []
    with atomic_dir(target) as tmp:
        (tmp / "a").write_text("1")
    assert (target / "a").read_text() == "1"
    with atomic_dir(target) as tmp:
        (tmp / "b").write_text("2")
    assert sorted(p.name for p in target.iterdir()) == ["a", "b"]


def test_unwritable_targets(tmp_path):
    (tmp_path / "file").write_text("x")
    with pytest.raises(MovError, match="not a folder"), atomic_file(tmp_path / "file" / "child"):
        pass
    with pytest.raises(MovError, match="a file of that name"), atomic_dir(tmp_path / "file"):
        pass
