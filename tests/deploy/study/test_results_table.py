"""The study's tidy table: rows round-trip with their types, and a bad file is one clear line."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from scenaug.deploy.study.results import COLUMNS, ResultRow, ResultsTableError, read_table, write_table


def rows() -> list[ResultRow]:
    return [
        ResultRow("s1", method, seed, steps, 12.5 * steps, "paper8", "env2", "env2/task1", score, score > -1,
                  "reached" if score > -1 else "collided", 0.8 if score > -1 else 0.0, 21.3)
        for method, seed, steps, score in (("sac_sr", 0, 2000, -1.0), ("sac_saug", 3, 4000, 0.25))
    ]  # fmt: skip


@pytest.mark.parametrize("name", ["results.csv", "results.parquet"])
def test_rows_round_trip_with_their_types(tmp_path: Path, name: str) -> None:
    if name.endswith(".parquet"):
        pytest.importorskip("pyarrow")
    table = read_table(write_table(tmp_path / name, rows()))
    assert list(table) == list(COLUMNS)
    assert table["method"].tolist() == ["sac_sr", "sac_saug"] and table["seed"].dtype == np.int64
    assert table["success"].tolist() == [False, True] and table["score"].tolist() == [-1.0, 0.25]
    assert table["wall_s"].tolist() == [25000.0, 50000.0] and table["outcome"].tolist() == ["collided", "reached"]
    assert not (tmp_path / (name + ".tmp")).exists()


def test_a_missing_column_is_named(tmp_path: Path) -> None:
    path = tmp_path / "results.csv"
    path.write_text("study,method\ns,sac_sr\n")
    with pytest.raises(ResultsTableError, match=r"results.csv: missing column\(s\) seed, env_steps"):
        read_table(path)


def test_a_short_row_and_a_bad_number_are_named(tmp_path: Path) -> None:
    path = write_table(tmp_path / "results.csv", rows())
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], lines[1], "s1,sac_sr,0"]) + "\n")
    with pytest.raises(ResultsTableError, match=r"results.csv:3: 3 fields, the header has 13"):
        read_table(path)
    path.write_text("\n".join([lines[0], lines[1].replace(",2000,", ",two,")]) + "\n")
    with pytest.raises(ResultsTableError, match="column env_steps"):
        read_table(path)
    with pytest.raises(ResultsTableError, match="no results table there"):
        read_table(tmp_path / "absent.csv")
