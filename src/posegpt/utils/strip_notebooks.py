"""Notebooks are committed without outputs: ``python -m posegpt.utils.strip_notebooks FILES``.

Stripping empties every code cell's outputs and execution count, drops the timings an
executor records in cell metadata, and keeps only the kernel's name and language in the
notebook's metadata (not the version a machine happened to run), so a notebook's diff is
its source. ``--check`` changes nothing and exits 1 naming the notebooks that need it
(``make lint`` runs it; ``make strip-notebooks`` strips).
"""

from __future__ import annotations

import argparse
import copy
import sys
from pathlib import Path

import nbformat

from posegpt.errors import BadInputError, report_user_errors

# Per-cell metadata an executor or a front end writes as it runs.
RUN_METADATA = ("execution", "collapsed", "scrolled")


def stripped(nb: nbformat.NotebookNode) -> nbformat.NotebookNode:
    """A copy of ``nb`` without outputs, execution counts and run metadata."""
    nb = copy.deepcopy(nb)
    for cell in nb.cells:
        for key in RUN_METADATA:
            cell.metadata.pop(key, None)
        if cell.cell_type == "code":
            cell.outputs = []
            cell.execution_count = None
    kept = {"kernelspec": nb.metadata.get("kernelspec")}
    language = nb.metadata.get("language_info", {}).get("name")
    if language:
        kept["language_info"] = {"name": language}
    nb.metadata = nbformat.from_dict({k: v for k, v in kept.items() if v})
    return nb


def read_notebook(path: str | Path) -> nbformat.NotebookNode:
    """The notebook at ``path``, as stored; a file that is not one is an error naming it."""
    try:
        return nbformat.read(path, as_version=nbformat.NO_CONVERT)
    except (OSError, ValueError, KeyError) as err:
        raise BadInputError(f"{path}: not a readable notebook ({err})") from err


def needs_stripping(path: str | Path) -> bool:
    """Whether the notebook file at ``path`` holds anything :func:`stripped` removes."""
    nb = read_notebook(path)
    return stripped(nb) != nb


def strip_file(path: str | Path) -> bool:
    """Strip the notebook file at ``path`` in place; whether it changed."""
    nb = read_notebook(path)
    clean = stripped(nb)
    if clean == nb:
        return False
    nbformat.write(clean, path)
    return True


@report_user_errors
def main(argv: list[str] | None = None) -> int:
    """Strip the notebooks named, or with ``--check`` list those that need it (exit 1);
    an unreadable one is ``error: ...`` and exit 2."""
    parser = argparse.ArgumentParser(prog="python -m posegpt.utils.strip_notebooks")
    parser.add_argument("notebooks", nargs="+", type=Path)
    parser.add_argument(
        "--check", action="store_true", help="change nothing; exit 1 if any needs it"
    )
    args = parser.parse_args(argv)
    if args.check:
        dirty = [p for p in args.notebooks if needs_stripping(p)]
        for path in dirty:
            print(
                f"{path}: holds outputs or run metadata; run make strip-notebooks", file=sys.stderr
            )
        return 1 if dirty else 0
    for path in args.notebooks:
        if strip_file(path):
            print(f"stripped {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
