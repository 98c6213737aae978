"""The documentation resolves inside the repository: every "DESIGN §N" a docstring, caption or page cites is a
section of docs/design.md, every relative link of the README and of docs/ names a file that exists, and the
README stays a front door."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _design_sections() -> set[str]:
    text = (ROOT / "docs" / "design.md").read_text(encoding="utf-8")
    return set(re.findall(r"^## (\d+)\. ", text, flags=re.M))


def test_every_design_citation_names_a_section_of_docs_design() -> None:
    sections = _design_sections()
    assert sections >= {str(n) for n in range(1, 10)}
    cited: dict[str, list[str]] = {}
    files = [*ROOT.glob("fieldkit/**/*.py"), *ROOT.glob("scripts/*.py"), *ROOT.glob("docs/*.md"), ROOT / "README.md"]
    for path in files:
        for number in re.findall(r"DESIGN §(\d+)", path.read_text(encoding="utf-8")):
            cited.setdefault(number, []).append(str(path.relative_to(ROOT)))
    assert len(cited) >= 5  # the citations this test guards are there
    missing = {n: where for n, where in cited.items() if n not in sections}
    assert not missing, f"DESIGN sections cited but not in docs/design.md: {missing}"


def test_relative_links_of_readme_and_docs_exist() -> None:
    broken = []
    for page in [ROOT / "README.md", *ROOT.glob("docs/*.md")]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text(encoding="utf-8")):
            if "://" in target or target.startswith("mailto:"):
                continue
            if not (page.parent / target).exists():
                broken.append(f"{page.relative_to(ROOT)} -> {target}")
    assert not broken, broken


def test_readme_is_a_front_door() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    assert len(text.splitlines()) <= 200
    assert "make demo" in text and "make test" in text
    for page in ("design", "controllers", "replay", "study", "io", "identification", "conventions", "robustness",
                 "benchmarks"):
        assert f"(docs/{page}.md)" in text, page
