"""What the experiments' reports share: the generated block in a results page, the command a table names."""

from __future__ import annotations

import shutil
import sys
from pathlib import Path

import pytest

from experiments.active.run import main as active_main
from experiments.report import mean_2se, run_command, signed, write_block
from experiments.repro.run import main as repro_main


def test_the_block_replaces_only_the_text_between_its_markers(tmp_path):
    page = tmp_path / "reproduction.md"
    page.write_text("# top\n<!-- x:begin -->\nold\nlines\n<!-- x:end -->\nbelow\n")
    write_block(page, "x", "new table\n")
    assert page.read_text() == "# top\n<!-- x:begin -->\nnew table\n<!-- x:end -->\nbelow\n"
    write_block(page, "x", "again")
    assert page.read_text() == "# top\n<!-- x:begin -->\nagain\n<!-- x:end -->\nbelow\n"


@pytest.mark.parametrize("text, expected", [
    ("# Results\n\nSome words.\n\n", "# Results\n\nSome words.\n\n<!-- x:begin -->\nnew\n<!-- x:end -->\n"),
    ("", "<!-- x:begin -->\nnew\n<!-- x:end -->\n"),
])
def test_a_page_without_the_markers_gets_them_with_the_block_at_its_end(tmp_path, text, expected):
    page = tmp_path / "page.md"
    page.write_text(text)
    write_block(page, "x", "new")
    assert page.read_text() == expected
    write_block(page, "x", "newer")  # the second time, between the markers it added
    assert page.read_text() == expected.replace("\nnew\n", "\nnewer\n")


@pytest.mark.parametrize("text", ["<!-- x:end -->\n<!-- x:begin -->\n", "<!-- x:begin -->\nno end\n",
                                  "<!-- x:begin -->\n<!-- x:begin -->\n<!-- x:end -->\n"])
def test_misplaced_markers_are_refused_and_the_page_kept(tmp_path, text):
    page = tmp_path / "page.md"
    page.write_text(text)
    with pytest.raises(ValueError, match="<!-- x:begin -->"):
        write_block(page, "x", "new")
    assert page.read_text() == text


def test_a_page_that_does_not_exist_is_an_error_and_is_not_made(tmp_path):
    page = tmp_path / "docs" / "missing.md"
    with pytest.raises(FileNotFoundError, match="missing.md: no such page"):
        write_block(page, "x", "new")
    assert not page.exists() and not page.parent.exists()


def test_a_rewritten_table_names_the_command_that_made_its_rows():
    assert run_command("experiments.repro", ["--workers", "2", "--report-only", "--page", "docs/r.md",
                                             "--out", "experiments/repro"]) \
        == "python -m experiments.repro --workers 2 --out experiments/repro"
    assert run_command("experiments.active", ["--page=docs/a.md", "--report-only"]) == "python -m experiments.active"


def test_mean_and_two_standard_errors_leave_out_missing_values():
    m, se, n = mean_2se([1.0, 3.0, None, float("nan")])
    assert (m, n) == (2.0, 2) and se == pytest.approx(2.0)  # sd sqrt(2), 2 SE = 2 sqrt(2) / sqrt(2)
    assert mean_2se([5.0])[2] == 1 and mean_2se([])[2] == 0


def test_the_reports_refuse_a_missing_page_or_missing_datasets_and_write_nothing(tmp_path, data_dir, monkeypatch, capsys):
    """`make report` in a data folder without the reproduction's datasets, or with a page that is not
    there: one clear error, exit status 2, and results.md and the plots are not rewritten."""
    out = tmp_path / "repro"
    out.mkdir()
    for name in ("plan.json", "results.json", "stop_rule.json"):
        shutil.copy(Path("experiments/repro") / name, out / name)
    page = tmp_path / "reproduction.md"
    cases = [(repro_main, ["--out", str(out), "--report-only", "--page", str(page)], "no such page"),
             (repro_main, ["--out", str(out), "--report-only"], "does not hold"),
             (active_main, ["--datasets", "1", "--work", str(tmp_path / "w"), "--out", str(out), "--report-only",
                            "--page", str(page)], "no such page")]
    for main, argv, said in cases:
        monkeypatch.setattr(sys, "argv", ["x", *argv])
        with pytest.raises(SystemExit) as e:
            main()
        assert e.value.code == 2 and said in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["plan.json", "results.json", "stop_rule.json"]
    assert not page.exists()


@pytest.mark.parametrize("x, digits, expected", [
    (12.34, 1, "+12.3"), (-3.06, 1, "-3.1"), (-0.4, 0, "-0.4"), (0.4, 0, "+0.4"), (-0.04, 1, "-0.04"),
    (0.0, 1, "+0.0"), (-0.0, 0, "+0"), (-1e-9, 1, "+0.0"), (-0.6, 0, "-1"),
])
def test_signed_never_prints_minus_zero_and_keeps_the_sign_of_a_small_lead(x, digits, expected):
    assert signed(x, digits) == expected
