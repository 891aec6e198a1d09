"""docs/architecture.md names only modules and folders that exist."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
#: Files the page names by their bare name, with the folder they live in.
CONTEXT = (
    "scorers",
    "sim",
    "sim/tasks",
    "drivers",
    "drivers/arm",
    "drivers/scio",
    "executive",
    "tests",
)


def named_paths(text: str) -> set[str]:
    """Backticked names that look like files or folders (no placeholders, no dotted APIs)."""
    names = set()
    for token in re.findall(r"`([^`\s]+)`", text):
        if "<" in token or "*" in token or token.startswith("../"):
            continue
        if token.endswith((".py", ".toml", ".md")) or token.endswith("/"):
            names.add(token)
    return names


def exists(name: str) -> bool:
    if (ROOT / name).exists():
        return True
    return any((ROOT / folder / name).exists() for folder in CONTEXT)


def test_every_module_the_architecture_page_names_exists():
    text = (ROOT / "docs" / "architecture.md").read_text()
    names = named_paths(text)
    assert len(names) > 30, "the page names the modules it describes"
    missing = sorted(name for name in names if not exists(name))
    assert not missing, f"docs/architecture.md names modules that do not exist: {missing}"


def test_every_dotted_module_the_page_names_imports():
    import importlib

    text = (ROOT / "docs" / "architecture.md").read_text()
    dotted = {
        token
        for token in re.findall(r"`([^`\s]+)`", text)
        if re.fullmatch(r"(executive|scorers|sim|drivers)(\.[A-Za-z_]+)+", token)
        and not token.endswith((".py", ".toml", ".md"))
    }
    assert dotted
    for name in sorted(dotted):
        parts = name.split(".")
        for cut in range(len(parts), 0, -1):
            try:
                module = importlib.import_module(".".join(parts[:cut]))
            except ModuleNotFoundError:
                continue
            for attribute in parts[cut:]:
                module = getattr(module, attribute)
            break
        else:
            raise AssertionError(f"{name} does not import")
