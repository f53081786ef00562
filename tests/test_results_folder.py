"""The one resumable results folder of the experiment and the campaign: repair, settings, typed rows."""
from __future__ import annotations

import json
import os

import pytest

from mavguide.campaign.folder import open_folder as open_campaign_folder
from mavguide.experiment.tables import CsvTable
from mavguide.results_folder import FolderError, open_folder

HEADER = "scenario,case,T\n"


def table(tmp_path) -> CsvTable:
    return CsvTable(tmp_path / "t.csv", ("scenario", "case", "T"), ("scenario", "case"))


def test_the_later_copy_of_a_key_is_dropped_in_the_experiments_tables_too(tmp_path):
    """A row twice (two runs into one folder) would count twice in the tables: the first one stays."""
    t = table(tmp_path)
    t.path.write_text(HEADER + "x,1,2.5\nx,1,2.75\ny,2,3.5\n")
    assert t.repair() == ({("x", "1"), ("y", "2")}, 1)
    assert t.read() == [{"scenario": "x", "case": 1, "T": 2.5}, {"scenario": "y", "case": 2, "T": 3.5}]


def test_a_malformed_middle_line_is_dropped_by_a_rename_and_a_torn_tail_by_a_truncation(tmp_path):
    t = table(tmp_path)
    t.path.write_text(HEADER + "x,1,2.5\nx,one,2.5\ny,2,\nz,3,4")
    inode = t.path.stat().st_ino
    assert t.repair() == ({("x", "1"), ("y", "2")}, 2)
    assert t.path.read_text() == HEADER + "x,1,2.5\ny,2,\n"
    assert t.path.stat().st_ino != inode and not (tmp_path / "t.csv.repair").exists()
    assert t.read()[1]["T"] != t.read()[1]["T"]  # an empty number is NaN
    t.path.write_text(HEADER + "x,1,2.5\ny,2,3")
    inode = t.path.stat().st_ino
    assert t.repair() == ({("x", "1")}, 1) and t.path.stat().st_ino == inode


def test_other_settings_are_refused_with_the_nested_field_that_differs(tmp_path):
    out = tmp_path / "out"
    tables = {"t": CsvTable(out / "t.csv", ("scenario", "case", "T"), ("scenario", "case"))}
    settings = {"seed": 1, "box": {"low": 1.0, "high": 2.0}}
    assert open_folder(out, settings, tables, "a run").rows_present == 0
    assert json.loads((out / "settings.json").read_text()) == settings
    with pytest.raises(FolderError, match=r"holds a run with other settings \(box\.high: 2\.0 there, 3\.0 now\)"):
        open_folder(out, {"seed": 1, "box": {"low": 1.0, "high": 3.0}}, tables, "a run")
    os.remove(out / "settings.json")
    with pytest.raises(FolderError, match="holds results but no settings.json"):
        open_folder(out, settings, tables, "a run")


def test_the_campaign_resumes_from_the_same_folder_code(tmp_path):
    from mavguide.campaign.task import RESULT_FIELDS

    out = tmp_path / "campaign"
    settings = {"format": 1, "seed": 3}
    folder = open_campaign_folder(out, settings)
    assert folder.done == frozenset() and folder.dropped == 0
    row = {name: "" for name in RESULT_FIELDS} | {"run": 4, "status": "landed"}
    with folder.appending() as (writer, handle):
        writer.writerow(folder.table.cells(row))
        handle.write("5,torn")
    again = open_campaign_folder(out, settings)
    assert again.done == frozenset({4}) and again.dropped == 1
    assert again.read()[0]["run"] == 4 and again.read()[0]["status"] == "landed"
