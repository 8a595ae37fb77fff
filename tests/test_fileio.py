"""Atomic writes: concurrent writers of one file never break each other, and a failed write leaves no trace."""

from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.fileio import atomic_write_text, csv_text, replacing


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


_cells = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.integers(-(2**62), 2**62),
    st.booleans(),
    st.text(alphabet=st.characters(codec="utf-8", exclude_categories=("Cs",)), max_size=6),
    st.none(),
)


@settings(max_examples=300, deadline=None)
@given(st.integers(0, 6), st.lists(st.sampled_from(["f", "i", "b", "s", "any", "f32"]),
                                      min_size=1, max_size=4), st.data())
def test_csv_text_is_what_pandas_writes(rows, kinds, data):
    columns = {}
    for j, kind in enumerate(kinds):
        if kind == "f":
            values = np.array(data.draw(st.lists(st.floats(), min_size=rows, max_size=rows)), dtype=np.float64)
        elif kind == "f32":
            values = np.array(data.draw(st.lists(st.floats(width=32), min_size=rows, max_size=rows)), np.float32)
        elif kind == "i":
            values = np.array(data.draw(st.lists(st.integers(-(2**62), 2**62), min_size=rows, max_size=rows)))
        elif kind == "b":
            values = np.array(data.draw(st.lists(st.booleans(), min_size=rows, max_size=rows)), dtype=bool)
        elif kind == "s":
            values = pd.Series(data.draw(st.lists(st.text(max_size=5), min_size=rows, max_size=rows)), dtype=object)
        else:
            values = pd.Series(data.draw(st.lists(_cells, min_size=rows, max_size=rows)), dtype=object)
        columns[f"c{j}"] = values
    frame = pd.DataFrame(columns)
    assert csv_text(frame) == frame.to_csv(index=False)


def test_csv_text_takes_the_plain_path_for_a_scores_table():
    frame = pd.DataFrame({"run": ["a/b", "a/b"], "frame": [0, 1], "misbehaviour": np.array([0, 1], np.int8),
                          "loss": [np.nan, 0.1]})
    assert csv_text(frame) == "run,frame,misbehaviour,loss\na/b,0,0,\na/b,1,1,0.1\n" == frame.to_csv(index=False)
