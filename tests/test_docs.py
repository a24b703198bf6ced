"""The README and the pages of docs/ name only commands and flags that exist: every ``activegrasp CMD ...``
in a code span or block, and the ``--flags`` written after it, are checked against the CLI's parsers."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PAGES = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def _code(text: str) -> list[str]:
    """The code of a markdown page: fenced blocks (a shell line continued with a backslash joined) and inline spans."""
    blocks = re.findall(r"```[a-z]*\n(.*?)```", text, flags=re.S)
    rest = re.sub(r"```[a-z]*\n.*?```", "", text, flags=re.S)
    lines = [ln for b in blocks for ln in b.replace("\\\n", " ").splitlines()]
    return lines + re.findall(r"`([^`\n]+)`", rest)


def _invocations(text: str) -> list[tuple[str, list[str]]]:
    """(command, flags) of every ``activegrasp CMD`` in the page's code (``|`` in a table cell is an alternative, not
    a pipe; ``#`` starts a comment)."""
    out = []
    for code in _code(text):
        code = code.split(" #", 1)[0]
        for m in re.finditer(r"activegrasp\s+([a-z]+)((?:\s+[^;&]*?)?)(?=$|;|&&|\s\|\s(?!-))", code):
            out.append((m.group(1), re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", m.group(2))))
    return out


def _parsers():
    from activegrasp.cli.main import build_parser

    top, subs = build_parser()
    flags = {name: {s for a in p._actions for s in a.option_strings} for name, p in subs.items()}
    return set(subs), flags


def test_the_pages_exist_and_the_readme_is_a_front_page():
    assert (ROOT / "docs").is_dir() and len(PAGES) >= 10
    assert len((ROOT / "README.md").read_text().splitlines()) <= 250
    readme = (ROOT / "README.md").read_text()
    for page in PAGES[1:]:
        assert f"docs/{page.name}" in readme, f"the README does not point to {page.name}"


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_command_and_flag_a_page_names_exists(page):
    commands, flags = _parsers()
    found = _invocations(page.read_text())
    for cmd, fl in found:
        assert cmd in commands, f"{page.name}: `activegrasp {cmd}` is not a command"
        missing = [f for f in fl if f not in flags[cmd] and f not in ("--help",)]
        assert not missing, f"{page.name}: activegrasp {cmd} has no {', '.join(missing)}"


@pytest.mark.parametrize("page", PAGES, ids=[p.name for p in PAGES])
def test_every_flag_a_page_names_belongs_to_some_command(page):
    """Flags named without their command (``evaluate --json`` in prose, ``--recipe teach``) exist somewhere."""
    _, flags = _parsers()
    known = set().union(*flags.values()) | {"--help"}
    named = {f for code in _code(page.read_text()) for f in re.findall(r"(?<![\w-])(--[a-z][a-z0-9-]*)", code)}
    non_cli = {"--extra-index-url", "--index-url", "--no-sandbox", "--headless", "--screenshot", "--window-size",
               "--disable-gpu", "--head", "--address", "--port", "--num-cpus", "--durations"}  # pip's, chromium's, ray's, pytest's
    assert not sorted(named - known - non_cli - _benchmark_flags()), f"{page.name}: {sorted(named - known - non_cli)}"


def _benchmark_flags() -> set[str]:
    """The flags the scripts in benchmarks/ declare (``add_argument("--x"``)."""
    return {f for p in (ROOT / "benchmarks").glob("*.py")
            for f in re.findall(r"add_argument\(\s*\"(--[a-z][a-z0-9-]*)\"", p.read_text())}


def test_the_checker_catches_a_wrong_flag():
    commands, flags = _parsers()
    found = _invocations("run `activegrasp train --data a.h5 --epochz 3` or\n```bash\nactivegrasp plann --model m.pt\n```\n")
    assert ("train", ["--data", "--epochz"]) in found and any(c == "plann" for c, _ in found)
    assert "--epochz" not in flags["train"] and "plann" not in commands


def _script(name: str):
    """A script of benchmarks/ as a module (they are not a package)."""
    import importlib.util

    spec = importlib.util.spec_from_file_location(f"_bench_{name}", ROOT / "benchmarks" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_results_page_and_the_readme_headline_are_up_to_date_with_the_records():
    """docs/results.md and the README's headline block, generated again from the checked-in records, are the
    checked-in ones (figures left as they are): no number on them is typed."""
    page = _script("results_page")
    assert page.page(None) == (ROOT / "docs" / "results.md").read_text(), "run python benchmarks/results_page.py"
    assert page.readme_block() in (ROOT / "README.md").read_text(), "run python benchmarks/results_page.py"
    for img in re.findall(r"!\[[^]]*\]\(([^)]+)\)", (ROOT / "docs" / "results.md").read_text()):
        assert (ROOT / "docs" / img).resolve().is_file(), img


DIARY = re.compile(r"so far|under way|contended|\bfamily[- ]\d+", re.I)


@pytest.mark.parametrize("page", ["README.md", "docs/results.md", "docs/experiment.md"])
def test_the_front_pages_hold_no_diary(page):
    """How a run was made (dates of sessions, machines busy beside it, CPU families) belongs in its records' NOTES.md."""
    text = (ROOT / page).read_text()
    assert not DIARY.findall(text), DIARY.findall(text)[:5]
    if page == "docs/experiment.md":
        assert len(text.splitlines()) <= 250


def test_every_run_folder_has_notes_up_to_date_with_its_records():
    notes = _script("run_notes")
    folders = notes.run_folders()
    assert len(folders) >= 10
    for f in folders:
        assert (f / "NOTES.md").is_file(), f"{f} has no NOTES.md"
        assert notes.render(f) == (f / "NOTES.md").read_text(), f"run python benchmarks/run_notes.py ({f.name})"


ABSOLUTE = re.compile(rb'"/[^"\s/]|\s/(?:work|home|tmp|root|Users|mnt)/')


def test_no_checked_in_record_holds_an_absolute_path():
    """The records travel: paths relative to their run folder, objects folders by name and digest."""
    held = []
    for p in sorted((ROOT / "benchmarks" / "results").rglob("*.json")):
        b = p.read_bytes()
        if (b'"/' in b or b" /" in b) and ABSOLUTE.search(b):
            held.append(str(p.relative_to(ROOT)))
    assert not held, held[:5]
