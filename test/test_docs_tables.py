"""The generated parts of README.md and docs/*.md hold exactly what the package computes now: the
parameter table (the schema) and every measured table (the offline core, the analysis, the
scorecard, the campaigns). A part that differs: ``python -m hfv_control.tools.docs --write``, then
read the diff (a number that moved is a change of the package's behaviour, or of its documents).

The scorecard's parts (15-20 s) are marked slow; the two campaigns of 50 flights a row and their
final loops (a minute or two) run under ``make soak``."""
import pytest

from hfv_control.tools import docs

pytestmark = pytest.mark.filterwarnings("ignore::hfv_control.core.projection.ProjectionWarning")


def parts(tier):
    return [pytest.param(path, name, id=f"{path.name}:{name}") for path in docs.files()
            for name in docs.names_in(path.read_text(encoding="utf-8")) if docs.PARTS[name].tier == tier]


def check(path, name):
    copies = docs.current(path.read_text(encoding="utf-8"), name)
    assert copies, f"{path.name} holds no copy of {name}"
    for held, indent in copies:  # every copy the file holds
        assert held == docs.block(name, indent)


@pytest.mark.parametrize("path, name", parts("fast"))
def test_a_generated_part_holds_what_the_package_computes(path, name):
    check(path, name)


@pytest.mark.slow
@pytest.mark.parametrize("path, name", parts("slow"))
def test_the_scorecard_in_the_documents_is_the_scorecard(path, name):
    check(path, name)


@pytest.mark.soak
@pytest.mark.parametrize("path, name", parts("soak"))
def test_the_campaign_tables_are_the_campaigns(path, name):
    check(path, name)


def test_every_part_is_in_a_document_and_every_marker_names_a_part():
    held = {name for path in docs.files() for name in docs.names_in(path.read_text(encoding="utf-8"))}
    assert held == set(docs.PARTS)


def test_check_names_a_stale_part_and_write_regenerates_it_in_place(tmp_path, capsys):
    doc = tmp_path / "doc.md"
    part = "analysis-theta1-q"
    indented = f"- a list item:\n\n  {docs.begin(part)}\n\n  | old |\n\n  {docs.end(part)}\n"
    doc.write_text(f"intro\n\n{docs.begin('design-derivatives')}\n\nstale\n\n{docs.end('design-derivatives')}\n\n{indented}")
    assert docs.main(["--check", str(doc)]) == 1
    err = capsys.readouterr().err
    assert f"{doc}: design-derivatives" in err and f"{doc}: analysis-theta1-q" in err
    assert docs.main(["--write", str(doc), "--only", "design-derivatives"]) == 0
    assert docs.main(["--check", str(doc), "--only", "design-derivatives"]) == 0
    assert docs.main(["--write", str(doc)]) == 0
    assert docs.main(["--check", str(doc)]) == 0
    table = "\n".join("  " + line for line in docs.content("analysis-theta1-q").split("\n"))
    assert doc.read_text() == (f"intro\n\n{docs.block('design-derivatives')}\n\n- a list item:\n\n"
                               f"  {docs.begin('analysis-theta1-q')}\n\n{table}\n\n  {docs.end('analysis-theta1-q')}\n")


def test_a_marker_naming_no_part_is_refused():
    with pytest.raises(ValueError, match="'design-seed', which is not a part"):
        docs.names_in(docs.begin("design-seed"))


def test_a_part_held_twice_is_checked_and_written_at_each_place_and_nowhere_else(tmp_path):
    """Each copy of a part is its own span: both are checked and rewritten, and the same text
    outside the markers (a quotation of the old table) is left as it is."""
    doc = tmp_path / "doc.md"
    stale_part = f"{docs.begin('design-derivatives')}\n\nstale\n\n{docs.end('design-derivatives')}"
    whole = docs.block("design-derivatives")
    doc.write_text(f"{whole}\n\n{stale_part}\n\nquoted: stale\n")
    assert docs.stale(doc) == ["design-derivatives"]
    assert docs.update(doc)
    assert doc.read_text() == f"{whole}\n\n{whole}\n\nquoted: stale\n"
    assert docs.stale(doc) == []


def test_a_part_in_no_tier_is_refused():
    with pytest.raises(ValueError, match="tier 'slwo'"):
        docs.Part(lambda: "", "slwo")
