"""The documents the source cites exist in the project (not only in a developer's
../shared folder)."""

import re

from tests.conftest import ROOT

# Markdown files the code writes (results, reports), not documents it cites.
WRITTEN = {"metrics.md", "report.md", "summary.md"}


def test_cited_documents_exist():
    missing = []
    for path in sorted((ROOT / "src").rglob("*.py")):
        for name in re.findall(r"[\w./-]+\.md\b", path.read_text()):
            if name.rsplit("/", 1)[-1] in WRITTEN:
                continue
            if not (ROOT / name).is_file():
                missing.append(f"{path.relative_to(ROOT)}: {name}")
    assert not missing, missing
