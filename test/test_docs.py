"""Issue 28 §5: the README is the front door and the reference lives in docs/, one page per concern. Every
relative link of README.md and docs/*.md reaches a file, every #anchor a heading of it (GitHub's slugs), and
every page of docs/ is linked from the README."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def slugs(path: Path) -> set[str]:
    """GitHub's anchors of a Markdown file's headings (outside code fences)."""
    out, fence = set(), False
    for line in path.read_text().splitlines():
        if line.lstrip().startswith("```"):
            fence = not fence
        m = None if fence else re.match(r"^#{1,6} (.*)", line)
        if m:
            out.add(re.sub(r"[^\w\- ]", "", m.group(1).strip().lower()).replace(" ", "-"))
    return out


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def test_every_link_reaches_its_file_and_heading() -> None:
    bad = []
    for page in pages():
        for target in LINK.findall(page.read_text()):
            if re.match(r"^[a-z]+:", target):
                continue  # http(s), mailto: not checked here
            file, _, anchor = target.partition("#")
            dest = (page.parent / file).resolve() if file else page
            if not dest.is_file():
                bad.append(f"{page.name}: {target} (no file)")
            elif anchor and dest.suffix == ".md" and anchor not in slugs(dest):
                bad.append(f"{page.name}: {target} (no heading)")
    assert not bad, bad


def test_the_readme_is_the_front_door_and_links_every_page() -> None:
    readme = (ROOT / "README.md").read_text()
    linked = {(ROOT / t.partition("#")[0]).resolve() for t in LINK.findall(readme) if not re.match(r"^[a-z]+:", t)}
    missing = [p.name for p in sorted((ROOT / "docs").glob("*.md")) if p.resolve() not in linked]
    assert not missing, missing
    assert len(readme.splitlines()) < 200  # the reference is in docs/
    assert "## The two commands" in readme and "## A 10-minute tour" in readme


def test_the_readme_lists_every_subcommand_and_every_node_lists_its_parameters() -> None:
    """Issue 38 §5: the README's command-line table names each `hexapod` subcommand; each node executable's
    --help is its parameter table (test_parameters.py checks the listing)."""
    from hexapod_ros.cli import app

    readme = (Path(__file__).resolve().parent.parent / "README.md").read_text()
    missing = [name for name in app.COMMANDS if f"| `hexapod {name}" not in readme]
    assert not missing, f"README.md's command-line table lacks: {', '.join(missing)}"
