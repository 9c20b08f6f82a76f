"""The README and docs/ stay true: the set-up commands, CI's command, the parameter tables and
the links between the pages."""

import re
from pathlib import Path
from urllib.parse import unquote

from wmr_control.paths.reference import PATHS, path_fields
from wmr_control.sim.config import all_specs

REPO = Path(__file__).resolve().parents[1]
README = (REPO / "README.md").read_text()
PARAMETERS = (REPO / "docs" / "parameters.md").read_text()  # the tables of the keys
PAGES = [REPO / "README.md", *sorted((REPO / "docs").glob("*.md"))]


def load_tables():
    import importlib.util

    script = REPO / "tools" / "param_tables.py"
    spec = importlib.util.spec_from_file_location("param_tables", script)
    tables = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(tables)
    return tables


def first_commands():
    block = re.search(r"```bash\n(.*?)```", README, re.S).group(1)
    return [line.split("#")[0].strip() for line in block.splitlines() if line.strip()]


def test_first_two_commands_are_the_main_job_and_the_tests():
    main_job, tests = first_commands()[:2]
    assert main_job.startswith("./wmr bringup --trajectory lemniscate --lockstep")
    assert tests == "./run-tests"
    assert "./run-tests" in (REPO / ".ci" / "run").read_text()


def test_parameter_tables_are_current():
    """Regenerate with: .venv/bin/python tools/param_tables.py --update"""
    tables = load_tables()
    assert set(tables.PAGES) == set(tables.BLOCKS)
    for name, render in tables.BLOCKS.items():
        page = (REPO / tables.PAGES[name]).read_text()
        begin, end = tables.markers(name)
        assert page.split(begin, 1)[1].split(end, 1)[0] == render(), name


def test_every_parameter_is_documented():
    for key in all_specs():
        assert f"`{key}`" in PARAMETERS, key
    for name in PATHS:
        for key in path_fields(name):
            assert f"`{key}`" in PARAMETERS, key


# Links ---------------------------------------------------------------------------------------

LINK = re.compile(r"!?\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")


def without_code_blocks(text: str) -> str:
    return re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)


def prose(text: str) -> str:
    """The text without fenced code blocks and code spans (whose brackets are no links)."""
    return re.sub(r"`[^`\n]*`", "", without_code_blocks(text))


def anchors(text: str) -> set[str]:
    """The anchors GitHub gives the headings of a page."""
    seen: dict[str, int] = {}
    out = set()
    for heading in re.findall(r"^#{1,6}\s+(.*?)\s*#*\s*$", without_code_blocks(text), re.M):
        slug = re.sub(r"[^\w\- ]", "", heading.lower().replace("`", "")).replace(" ", "-")
        n = seen.get(slug, 0)
        seen[slug] = n + 1
        out.add(slug if n == 0 else f"{slug}-{n}")
    return out


def links(page: Path):
    for target in LINK.findall(prose(page.read_text())):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):  # https:, mailto: ...
            continue
        yield target


def test_every_relative_link_resolves():
    """Every relative link and image of README.md and docs/*.md names a file of the repository
    (and where it names a heading of a page, that heading exists); none leaves the repository."""
    problems = []
    for page in PAGES:
        for target in links(page):
            path, _, anchor = unquote(target).partition("#")
            file = (page.parent / path).resolve() if path else page
            if not file.is_relative_to(REPO) or not file.is_file():
                problems.append(f"{page.relative_to(REPO)}: {target}: no such file")
            elif anchor and file.suffix == ".md" and anchor not in anchors(file.read_text()):
                problems.append(f"{page.relative_to(REPO)}: {target}: no such heading")
    assert not problems, "\n".join(problems)


def test_the_readme_links_every_docs_page():
    readme_links = set(links(REPO / "README.md"))
    assert "docs/convergence.md" in readme_links
    for page in PAGES[1:]:
        assert f"docs/{page.name}" in readme_links, f"README does not link docs/{page.name}"


def test_no_page_cites_the_shared_folder():
    """The errata are docs/errata.md; nothing points outside the repository."""
    for page in PAGES:
        assert "../shared" not in page.read_text(), page.relative_to(REPO)
