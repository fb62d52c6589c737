"""Prepare a dataset's cache: python -m posegpt.data.prepare data=<name> data.root=<folder>

The logic is in :mod:`posegpt.data.preparation` (what preparing means) and
:mod:`posegpt.cli.prepare` (the command line).
"""

from posegpt.cli.prepare import main

if __name__ == "__main__":
    main()
