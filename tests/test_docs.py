"""The documentation: the README's size and commands, docs/ names that exist in the code, and no
development history in README.md, docs/ or edgeis/."""

from __future__ import annotations

import importlib
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
DOTTED = re.compile(r"`(edgeis(?:\.[a-z_0-9]+)+)((?:\.[A-Za-z_][A-Za-z_0-9]*)*)`")


def _resolve(dotted: str) -> bool:
    """Whether ``edgeis.a.b.Name.attr`` names a module, or an attribute under one."""
    parts = dotted.split(".")
    for split in range(len(parts), 0, -1):
        try:
            target = importlib.import_module(".".join(parts[:split]))
        except ImportError:
            continue
        for name in parts[split:]:
            if not hasattr(target, name):
                return False
            target = getattr(target, name)
        return True
    return False


TOKEN = re.compile(r"`([A-Za-z_][A-Za-z_0-9.]*)`")


def _references(text: str) -> list[str]:
    """Dotted names in backticks, and bare names that follow one on its line (``a.b.f``,
    ``g``: g is taken from a.b, the module f lives in)."""
    names = []
    for line in text.splitlines():
        parent = None
        for token in TOKEN.findall(line):
            if token.startswith("edgeis."):
                names.append(token)
                parent = token if _is_module(token) else token.rsplit(".", 1)[0]
            elif parent is not None and line.startswith("|") and token.isidentifier():
                names.append(f"{parent}.{token}")  # a table cell's further functions
    return names


def _is_module(dotted: str) -> bool:
    try:
        importlib.import_module(dotted)
    except ImportError:
        return False
    return True


@pytest.mark.parametrize("page", ["architecture.md", "model-card.md"])
def test_every_module_and_function_named_in_docs_exists(page):
    path = DOCS / page
    missing = [name for name in _references(path.read_text()) if not _resolve(name)]
    assert not missing, f"{page} names what the code does not have: {missing}"


README = ROOT / "README.md"
DEMO_COMMAND = "python3 -m venv .venv && .venv/bin/pip install -e . && .venv/bin/edgeis demo"
TEST_COMMAND = "python3 -m venv .venv && .venv/bin/pip install -e '.[dev]' && .venv/bin/pytest -q"
HISTORY = re.compile(
    r"\bsessions? \d|\bissue #?\d|#\d{1,3}\b|\bhost before\b|\bold host\b|\bprevious(ly)? "
    r"(host|machine|measured)|\bround of work\b|\bwas never lent\b|\bbundled before\b"
    r"|\bwas removed\b|\bthe (earlier|old) (rule|host|machine)\b",
    re.IGNORECASE,
)


def test_readme_is_short_and_keeps_the_two_set_up_commands():
    text = README.read_text()
    assert len(text.splitlines()) <= 250
    assert DEMO_COMMAND in text and TEST_COMMAND in text
    ci = (ROOT / ".ci" / "run").read_text().splitlines()
    assert TEST_COMMAND in ci  # .ci/run runs exactly the README's test command


def _texts() -> list[tuple[str, str]]:
    pages = [README, *sorted(DOCS.glob("*.md"))]
    sources = sorted((ROOT / "edgeis").rglob("*.py"))
    return [(str(p.relative_to(ROOT)), p.read_text()) for p in [*pages, *sources]]


def test_no_development_history_in_readme_docs_or_code():
    found = [
        f"{name}:{text[: m.start()].count(chr(10)) + 1}: {m.group(0)!r}"
        for name, text in _texts()
        for m in HISTORY.finditer(text)
    ]
    assert not found, "development history:\n" + "\n".join(found)


def test_docs_link_to_files_that_exist():
    for page in [README, *DOCS.glob("*.md")]:
        for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
            if target.startswith("http"):
                continue
            assert (page.parent / target).exists(), f"{page.name} links to missing {target}"
