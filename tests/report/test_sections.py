from pathlib import Path

from phri_intent.report.sections import replace_section


def test_replace_section_keeps_the_rest(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    page.write_text("head\n<!-- a -->\nold\n<!-- b -->\ntail\n", encoding="utf-8")
    replace_section(page, "<!-- a -->", "<!-- b -->", "<!-- a -->\nnew\n<!-- b -->")
    assert page.read_text(encoding="utf-8") == "head\n<!-- a -->\nnew\n<!-- b -->\ntail\n"


def test_replace_section_appends_when_the_markers_are_missing(tmp_path: Path) -> None:
    page = tmp_path / "p.md"
    replace_section(page, "<!-- a -->", "<!-- b -->", "<!-- a -->x<!-- b -->")
    assert page.read_text(encoding="utf-8") == "\n\n<!-- a -->x<!-- b -->\n"
    page.write_text("text\n\n", encoding="utf-8")
    replace_section(page, "<!-- a -->", "<!-- b -->", "S")
    assert page.read_text(encoding="utf-8") == "text\n\nS\n"
