"""Reading and validating scores tables: sorting, unscored cells, and every kind of malformed value."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from selforacle.errors import DataError, SelfOracleError
from selforacle.evaluation.scores_io import check_scores, read_scores, split_runs


def test_csv_is_sorted_by_run_then_frame_and_extra_columns_dropped(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("image,loss,frame,misbehaviour,run\nx, 0.5,2,0,10\ny,,1,1,9\nz,1e-3,0,0,10\n\n")
    df = read_scores(path)
    assert list(df.columns) == ["run", "frame", "misbehaviour", "loss"]
    assert df["run"].tolist() == ["9", "10", "10"]  # integer run names sort numerically
    assert df["frame"].tolist() == [1, 0, 2]
    assert np.isnan(df["loss"].iloc[0]) and df["loss"].iloc[2] == 0.5
    assert [r for r, _ in split_runs(df)] == ["9", "10"]


def test_without_run_column_all_rows_are_one_run_and_true_false_accepted(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("frame,misbehaviour,loss\n3,True,1\n1,false,2\n2,1.0,3\n")
    df = read_scores(path)
    assert df["run"].unique().tolist() == ["0"]
    assert df["misbehaviour"].tolist() == [0, 1, 1] and df["frame"].tolist() == [1, 2, 3]


@pytest.mark.parametrize(
    ("column", "values", "needle"),
    [
        ("loss", [1.0, np.inf], "row 1: column 'loss': an infinite value"),
        ("misbehaviour", [0, 3], "row 1: column 'misbehaviour'"),
        ("misbehaviour", [0.0, np.nan], "row 1: column 'misbehaviour': an empty cell"),
        ("frame", [0.0, 0.5], "row 1: column 'frame'"),
        ("frame", [4, 4], "row 0 and row 1: duplicate frame 4"),
        ("loss", ["1", "nan"], "'nan' is not allowed"),
        ("loss", ["1", "-inf"], "infinite value '-inf'"),
    ],
)
def test_dataframe_errors_name_row_and_column(column, values, needle):
    df = pd.DataFrame({"frame": [0, 1], "misbehaviour": [0, 0], "loss": [1.0, 2.0]})
    df[column] = values
    with pytest.raises(DataError, match=None) as info:
        check_scores(df)
    assert needle in str(info.value)
    assert isinstance(info.value, SelfOracleError)


def test_numeric_dataframe_nan_loss_means_unscored():
    df = check_scores(pd.DataFrame({"frame": [1, 0], "misbehaviour": [False, True], "loss": [np.nan, 1.0]}))
    assert df["misbehaviour"].tolist() == [1, 0] and np.isnan(df["loss"].iloc[1])


def test_missing_columns_message_lists_what_was_found():
    with pytest.raises(DataError, match=r"missing column\(s\) misbehaviour, loss; found: frame, x"):
        check_scores(pd.DataFrame({"frame": [1], "x": [2]}))


def test_csv_errors_carry_the_path_and_the_file_line(tmp_path):
    path = tmp_path / "s.csv"
    path.write_text("run,frame,misbehaviour,loss\n\na,0,0,1\na,1,0,\" \"\na,2,0,1x\n")
    with pytest.raises(DataError) as info:
        read_scores(path)
    assert str(info.value) == f"{path}: line 5: column 'loss': '1x' is not a number"
    path.write_text("run,frame,frame,loss\na,0,0,1\n")
    with pytest.raises(DataError, match="repeated column"):
        read_scores(path)
    with pytest.raises(DataError, match="no such file"):
        read_scores(tmp_path / "none.csv")


@settings(max_examples=40, deadline=None)
@given(st.lists(st.tuples(st.sampled_from(["a", "b", "10", "9"]), st.integers(-50, 50), st.booleans(),
                          st.one_of(st.none(), st.floats(-1e6, 1e6, allow_nan=False))), max_size=30))
def test_csv_round_trip_equals_the_dataframe_path(tmp_path_factory, rows):
    seen, unique = set(), []
    for r in rows:
        if (r[0], r[1]) not in seen:
            seen.add((r[0], r[1]))
            unique.append(r)
    if not unique:
        return
    df = pd.DataFrame([(run, f, int(m), np.nan if x is None else x) for run, f, m, x in unique],
                      columns=["run", "frame", "misbehaviour", "loss"])
    path = tmp_path_factory.mktemp("csv") / "s.csv"
    df.to_csv(path, index=False)  # NaN -> empty cell
    from_csv, from_df = read_scores(path), check_scores(df)
    assert from_csv[["run", "frame", "misbehaviour"]].equals(from_df[["run", "frame", "misbehaviour"]])
    np.testing.assert_array_equal(from_csv["loss"].to_numpy(), from_df["loss"].to_numpy())
