"""``mubot-jax merge``: a study split by NoA and run in separate folders, joined, is the whole study
(results.csv, the records, summary.md and the scorecard byte for byte); folders that are not one
study's parts are refused in one line before anything is written."""

from __future__ import annotations

import json
import shutil

import pytest

from test_cli import run_cli as main

TINY = ["--stiffness", "H", "--hm", "4", "--repeats", "1", "--updates", "3", "--rollouts", "4", "--elite", "2",
        "--duration", "0.4", "--window", "0.2", "--no-progress", "--no-refine"]
TINY_EXPLORE = ["--grid", "stiffness=0.03125,0.0625", "--grid", "hm=HM-4", "--repeats", "1", "--updates", "3",
                "--rollouts", "4", "--elite", "2", "--duration", "0.4", "--window", "0.2", "--no-progress", "--no-refine"]


@pytest.fixture(scope="module")
def sweeps(tmp_path_factory):
    base = tmp_path_factory.mktemp("merge")
    for name, noa in (("whole", "1,2"), ("a", "1"), ("b", "2")):
        assert main(["sweep", "--noa", noa, *TINY, "--out", str(base / name)]) == 0
    return base


def test_merging_the_noa_groups_run_apart_gives_the_whole_sweep(sweeps, tmp_path, capsys):
    out = tmp_path / "merged"
    capsys.readouterr()
    assert main(["merge", str(out), str(sweeps / "b"), str(sweeps / "a")]) == 0
    assert "Claims scorecard" in capsys.readouterr().out
    whole = sweeps / "whole"
    names = ["results.csv", "scorecard.json", *(p.relative_to(whole).as_posix() for p in (whole / "cases").iterdir())]
    for n in names:
        assert (out / n).read_bytes() == (whole / n).read_bytes(), n
    md = lambda f: (f / "summary.md").read_text().split("## Software")[0].replace(str(f), "OUT")  # noqa: E731
    assert md(out) == md(whole)
    assert json.loads((out / "settings.json").read_text())["settings"] == \
        json.loads((whole / "settings.json").read_text())["settings"]
    # the merged folder is a study folder like any other: a rerun serves it as finished
    assert main(["sweep", "--noa", "1,2", *TINY, "--out", str(out)]) == 0
    assert "already finished" in capsys.readouterr().err


def test_merging_explore_folders_gives_the_whole_explore(tmp_path):
    for name, noa in (("whole", "1,2"), ("a", "1"), ("b", "2")):
        assert main(["explore", "--grid", f"noa={noa}", *TINY_EXPLORE, "--out", str(tmp_path / name)]) == 0
    assert main(["merge", str(tmp_path / "m"), str(tmp_path / "a"), str(tmp_path / "b")]) == 0
    whole = tmp_path / "whole"
    for p in [whole / "results.csv", whole / "results.json", *(whole / "points").iterdir()]:
        rel = p.relative_to(whole)
        assert (tmp_path / "m" / rel).read_bytes() == p.read_bytes(), rel


def _one_line(capsys) -> str:
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.strip()]
    assert len(err) == 1, err
    return err[0]


def test_folders_that_are_not_one_studys_parts_are_refused_before_any_write(sweeps, tmp_path, capsys):
    a, b, whole = sweeps / "a", sweeps / "b", sweeps / "whole"
    other = tmp_path / "other"
    assert main(["sweep", "--noa", "2", *[x if x != "3" else "4" for x in TINY], "--out", str(other)]) == 0
    unfinished = tmp_path / "unfinished"
    assert main(["sweep", "--noa", "2", *TINY, "--stop-after-updates", "1", "--out", str(unfinished)]) == 3
    capsys.readouterr()
    cases = [([str(a), str(whole)], "both hold NoA 1"),
             ([str(a), str(other)], "differs in: updates"),
             ([str(a), str(unfinished)], "holds 1 of 3 updates"),
             ([str(a)], "at least two folders"),
             ([str(a), str(tmp_path)], "no settings.json")]
    for folders, fragment in cases:
        out = tmp_path / "m"
        assert main(["merge", str(out), *folders]) == 2, folders
        assert fragment in _one_line(capsys), folders
        assert not out.exists() or not any(out.iterdir())
        shutil.rmtree(out, ignore_errors=True)
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    assert main(["merge", str(tmp_path / "full"), str(a), str(b)]) == 2
    assert "is not empty" in _one_line(capsys)
