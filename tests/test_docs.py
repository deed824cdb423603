"""The documentation cannot drift: the schema page lists exactly the schema's attributes, the
README starts with the two commands of a fresh machine and stays short, no page points
outside the repository, and every relative link resolves."""
from __future__ import annotations

import re
from pathlib import Path

import pytest
from pxr import Sdf

ROOT = Path(__file__).resolve().parent.parent
README = ROOT / "README.md"
SCHEMA_PAGE = ROOT / "docs" / "usd-schema.md"
PAGES = sorted([README, ROOT / "CHANGELOG.md", ROOT / "schemas" / "README.md",
                *(ROOT / "docs").glob("*.md")])

INSTALL = ("python3 -m venv .venv && .venv/bin/pip install -e '.[test]' && "
           ".venv/bin/usdhand demo -o usdhand-demo")
TEST = ".venv/bin/python -m pytest -q"
MAX_README_LINES = 260

HAND_NAME = re.compile(r"(?<![\w:])(?:primvars:)?hand:[A-Za-z]+(?::[A-Za-z]+)*(?![\w:*])")
"""An attribute name such as ``hand:palm:uv`` or ``primvars:hand:sweepWeights``; a namespace
written with a trailing ``:`` or ``*`` (``hand:frame:*``) is not one."""
OUTSIDE = re.compile(r"\.\./shared|DESIGN\.md|PAPER\.md|sweep-lessons|\bissues? #?\d+|"
                     r"\bstop \d+|\bthis stop\b", re.IGNORECASE)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def schema_attributes() -> set[str]:
    layer = Sdf.Layer.FindOrOpen(str(ROOT / "schemas" / "schema.usda"))
    assert layer is not None
    prim = layer.GetPrimAtPath("/HandRigAPI")
    assert prim is not None
    names = {p.name for p in prim.properties if isinstance(p, Sdf.AttributeSpec)}
    assert len(names) > 50  # the whole rig, not an empty parse
    return names


def test_schema_page_lists_every_attribute_of_the_schema():
    text = SCHEMA_PAGE.read_text(encoding="utf-8")
    listed = set(re.findall(r"^\| `([^`]+)` \|", text, flags=re.MULTILINE))
    missing = sorted(schema_attributes() - listed)
    assert not missing, f"docs/usd-schema.md has no table row for {missing}"


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_hand_name_in_the_docs_is_in_the_schema(page):
    names = set(HAND_NAME.findall(page.read_text(encoding="utf-8")))
    unknown = sorted(names - schema_attributes())
    assert not unknown, f"{page.name} names attributes the schema does not have: {unknown}"


def test_readme_starts_with_the_two_commands_and_stays_short():
    lines = README.read_text(encoding="utf-8").splitlines()
    assert len(lines) <= MAX_README_LINES, f"README.md has {len(lines)} lines"
    body = [ln.strip() for ln in lines if ln.strip()]
    assert body[0].startswith("# ")
    assert body[1:3] == [INSTALL, TEST]


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_page_points_outside_the_repository(page):
    found = [m.group(0) for m in OUTSIDE.finditer(page.read_text(encoding="utf-8"))]
    assert not found, f"{page.name} mentions {found}"


def anchors(page: Path) -> set[str]:
    """The heading anchors of a Markdown page, as GitHub makes them."""
    out = set()
    for heading in re.findall(r"^#+ (.+)$", page.read_text(encoding="utf-8"), re.MULTILINE):
        slug = re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")
        out.add(slug)
    return out


@pytest.mark.parametrize("page", PAGES, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(page):
    broken = []
    for target in LINK.findall(page.read_text(encoding="utf-8")):
        if re.match(r"[a-z][a-z0-9+.-]*:", target):
            continue  # a URL
        file, _, anchor = target.partition("#")
        path = (page.parent / file).resolve() if file else page
        if not path.exists() or (ROOT not in path.parents and path != ROOT):
            broken.append(target)
        elif anchor and (path.suffix != ".md" or anchor not in anchors(path)):
            broken.append(target)
    assert not broken, f"{page.name}: links to missing files or headings {broken}"


def test_the_patterns_catch_what_they_are_for():
    assert HAND_NAME.findall("`hand:palm:uv`, `primvars:hand:sweepWeights`, hand:frame:*") \
        == ["hand:palm:uv", "primvars:hand:sweepWeights"]
    for bad in ("see ../shared/data", "DESIGN.md", "issue 15", "Issue #6", "this stop"):
        assert OUTSIDE.search(bad), bad
    assert not OUTSIDE.search("tissue 15 mm")
    assert LINK.findall("[a](docs/x.md#y) and [b](https://example.com)") == \
        ["docs/x.md#y", "https://example.com"]
    assert "palm-surface-31" in anchors(ROOT / "docs" / "method.md")


CODE_OUTSIDE = re.compile(r"DESIGN\.md|sweep-lessons|\.\./shared|notes/platform|"
                          r"\bissues? #?\d+", re.IGNORECASE)
"""What no docstring or comment of the code may point at: files outside the repository and
issue numbers."""


def _docstrings_and_comments(path: Path) -> list[tuple[int, str]]:
    """(line, text) of every comment and docstring of a Python file."""
    import ast
    import io
    import tokenize

    src = path.read_text(encoding="utf-8")
    out = [(tok.start[0], tok.string) for tok in tokenize.generate_tokens(io.StringIO(src).readline)
           if tok.type == tokenize.COMMENT]
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
        else:
            continue
        for i, stmt in enumerate(body):  # the docstring, and the attribute docstrings after it
            if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant) \
                    and isinstance(stmt.value.value, str):
                out.append((stmt.lineno, stmt.value.value))
    return out


CODE = sorted(p for folder in ("usdhand", "tests", "benchmarks")
              for p in (ROOT / folder).rglob("*.py"))


@pytest.mark.parametrize("path", CODE, ids=lambda p: p.relative_to(ROOT).as_posix())
def test_no_docstring_or_comment_points_outside_the_repository(path):
    found = [f"{path.name}:{line}: {m.group(0)}" for line, text in _docstrings_and_comments(path)
             for m in CODE_OUTSIDE.finditer(text)]
    assert not found, found


def test_the_code_pattern_catches_what_it_is_for():
    for bad in ("DESIGN.md", "notes/sweep-lessons.md", "../shared/data", "notes/platform.md",
                "issue 4", "Issue #19"):
        assert CODE_OUTSIDE.search(bad), bad
    assert not CODE_OUTSIDE.search("tissue 15 mm")
    assert _docstrings_and_comments(Path(__file__))  # this file has both

