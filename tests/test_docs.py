"""The documentation: the README's links into docs/ resolve, and docs/architecture.md names every module of the tree."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


def _anchors(md: str) -> set[str]:
    """Heading ids of a page: an explicit ``{#id}``, else the slug MkDocs gives the heading."""
    ids = set()
    fence = False
    for line in md.splitlines():
        if line.startswith("```"):
            fence = not fence
        m = None if fence else re.match(r"^#{1,6} (.*?)\s*(?:\{#([\w-]+)\})?\s*$", line)
        if m:
            text = re.sub(r"[`*]", "", m.group(1))
            ids.add(m.group(2) or re.sub(r"[\s]+", "-", re.sub(r"[^\w\s-]", "", text).strip().lower()))
    return ids


def test_the_readme_links_into_the_docs_resolve():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    links = re.findall(r"\]\((docs/[^)#\s]+)(?:#([\w-]+))?\)", readme)
    pages = {p for p, _ in links}
    assert {"docs/guide.md", "docs/commands.md", "docs/configuration.md", "docs/architecture.md"} <= pages, pages
    for page, anchor in links:
        assert (ROOT / page).is_file(), page
        if anchor:
            assert anchor in _anchors((ROOT / page).read_text(encoding="utf-8")), f"{page}#{anchor}"


def test_every_docs_page_is_in_the_mkdocs_nav():
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    assert sorted(p.name for p in DOCS.glob("*.md")) == sorted(set(re.findall(r"^\s+- [^:]+: ([\w-]+\.md)$", nav, re.M)))


def _documented_modules() -> set[str]:
    """The module paths docs/architecture.md names: per codegen stage section, per verify table row."""
    text = (DOCS / "architecture.md").read_text(encoding="utf-8")
    found: set[str] = set()
    package = None
    for line in text.splitlines():
        head = re.match(r"^### `(codegen/[\w/]+/)`", line)
        if head:
            package = head.group(1)
            continue
        if line.startswith("## "):
            package = None
        if package and line.startswith("| `"):
            cells = line.split(" | ")
            first = cells[0].strip("| ")
            if first.startswith("`campaign/`"):
                found |= {f"{package}campaign/{n}" for n in re.findall(r"`(\w+\.py)`", line)}
            else:
                found |= {f"{package}{n}" for n in re.findall(r"`(\w+\.py)`", first)}
    verify_rows = text.split("## `verify/`", 1)[1].split("\n## ", 1)[0]
    for line in verify_rows.splitlines():
        if not line.startswith("| `"):
            continue
        first, rest = line.split(" | ", 1)
        name = first.strip("| `")
        if name.endswith(".py"):
            found.add(f"verify/{name}")
        elif name.endswith("/"):
            main, _, pil = rest.partition("`pil/`")
            found |= {f"verify/{name}{n}" for n in re.findall(r"`(\w+\.py)`", main)}
            found |= {f"verify/{name}pil/{n}" for n in re.findall(r"`(\w+\.py)`", pil)}
    return found


def test_the_module_map_names_every_module_of_the_tree():
    tree = {str(p.relative_to(ROOT)) for pkg in ("codegen", "verify") for p in (ROOT / pkg).rglob("*.py")
            if p.name != "__init__.py" and not p.name.startswith("_") and p.parent != ROOT / "codegen"}
    documented = _documented_modules()
    assert sorted(tree - documented) == [], "modules missing from docs/architecture.md"
    assert sorted(documented - tree) == [], "docs/architecture.md names modules that do not exist"
