"""Atomic writes: concurrent writers of one file never break each other, and a failed write leaves no trace."""

from concurrent.futures import ThreadPoolExecutor

import pytest

from selforacle.fileio import atomic_write_text, replacing


def test_concurrent_writers_of_one_file_all_succeed(tmp_path):
    target = tmp_path / "grid.csv"
    texts = [f"writer {i}\n" * 200 for i in range(8)]

    def write(i):
        for _ in range(25):
            atomic_write_text(target, texts[i])

    with ThreadPoolExecutor(8) as pool:
        list(pool.map(write, range(8)))  # re-raises any writer's error (a shared temp name made renames fail)
    assert target.read_text() in texts
    assert [p.name for p in tmp_path.iterdir()] == ["grid.csv"]  # no temporary files left behind


def test_a_failed_write_keeps_the_old_file_and_removes_the_temporary(tmp_path):
    target = tmp_path / "a.txt"
    target.write_text("old")
    with pytest.raises(RuntimeError), replacing(target) as tmp:
        tmp.write_text("half")
        raise RuntimeError("writer died")
    assert target.read_text() == "old" and [p.name for p in tmp_path.iterdir()] == ["a.txt"]
